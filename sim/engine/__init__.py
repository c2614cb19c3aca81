"""The simulator: a dynamic Cosserat rod injected into a horizontal frictional pipe.

    from sim.engine import simulate
    result = simulate(case, progress=True)
    result.events.l_h_m, result.force_n, result.centreline_m

    run = Injection(case)          # or step it yourself, at any speed
    run.advance(2.0, 0.1); run.advance(1.0, -0.1); result = run.result()

Layers: `kernels` (numba: strains, forces, contact, friction, many steps per
call), `state` (array allocation, a thin stepper reused by the validations),
`stability` (the automatic time step), `events` (P_h, tip stop, self-contact),
`run` (`Injection`: one rod state stepped chunk by chunk at a speed its caller
sets; `simulate`: the scripted injection, hold and withdrawal, progress, stop,
blow-up errors).
"""

from sim.engine.result import Events, SimResult
from sim.engine.run import Injection, simulate
from sim.engine.stability import StepLimit, choose_dt, step_limit

__all__ = ["Events", "Injection", "SimResult", "StepLimit", "choose_dt", "simulate", "step_limit"]
