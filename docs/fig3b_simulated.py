"""The README's simulated Fig. 3b: the paper's D = 12 mm case through lock-up and
back out, beside the closed form (Eqs. 6, 8; Eq. 6 with the sign of the motion on
the way out), drawn by `analysis.figures.fig3b`.

Run: python docs/fig3b_simulated.py [OUT.png]   (default docs/images/fig3b-sim.png)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from analysis.figures import Series, fig3b
from sim.engine import simulate
from sim.presets import DEFAULT

BIN_M = 2e-3
"""P is averaged over 2 mm of injection (sliding friction does not damp axial waves)."""


def binned(length: np.ndarray, force: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean force per BIN_M of injected length."""
    k = np.floor(length / BIN_M).astype(int)
    keys, inv = np.unique(k, return_inverse=True)
    total = np.bincount(inv, weights=force)
    count = np.bincount(inv)
    return (keys + 0.5) * BIN_M, total / count


def main(out: str = "docs/images/fig3b-sim.png") -> Path:
    case = DEFAULT.with_overrides(
        {
            "injection.hold_s": 0.5,
            "injection.withdraw_speed_m_s": 0.1,
            "injection.withdraw_to_m": 0.05,
        }
    )
    r = simulate(case)
    ev = r.events
    assert r.speed_m_s is not None
    rod = case.rod
    mu, w = case.friction.mu, rod.weight_per_length
    inj = r.speed_m_s > 0
    out_ = r.speed_m_s < 0
    l_in, p_in = binned(r.injected_length_m[inj], r.force_n[inj])
    l_out, p_out = binned(r.injected_length_m[out_], r.force_n[out_])
    top = float(p_in.max())
    series = [
        Series("simulation, injecting", l_in, p_in, ev.l_h_m),
        Series("simulation, withdrawing", l_out, p_out, style="."),
        Series("Eq. 6 pulled out: -mu w l", l_out, -mu * w * l_out, style="-"),
    ]
    if ev.l_l_tip_stop_m is not None and ev.l_l_self_contact_m is not None:
        a, b = ev.l_l_tip_stop_m, ev.l_l_self_contact_m
        series.append(
            Series(
                f"lock-up: tip stops {a:.3f} m, first self-contact {b:.3f} m",
                np.array([a, a, np.nan, b, b]),
                np.array([0.0, top, np.nan, 0.0, top]),
                style="-",
            )
        )
    path = fig3b(series, out, EI=rod.bending_stiffness, w=w, dr=case.dr_m, mu=mu)
    print(
        f"l_h {ev.l_h_m:.3f} m, first self-contact {ev.l_l_self_contact_m:.3f} m, tip stop "
        f"{ev.l_l_tip_stop_m:.3f} m, P at the end of injection {p_in[-1]:.3f} N, "
        f"max rod-rod penetration {r.metadata['max_self_penetration_over_d']:.2%} of d; {path}"
    )
    return path


if __name__ == "__main__":
    main(*sys.argv[1:2])
