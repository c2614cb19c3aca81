"""Why the force before l_h falls short of Eq. 6 at large clearance (issue 16, item 3).

Injects the paper's rod (clamped, 5 mm elements) into the pipes given and, every
2 mm of injection up to 2 cm past l_h, takes apart the force at the injector:

* P / (mu w l): the measured force (mean over the 2 mm) against Eq. 6;
* the tip's speed over the injection speed (a stalled tip is 0);
* along the rod, each node in contact with the wall either sticks (the contact
  point's slip speed, node velocity plus the section's spin times r, below
  `STICK_SPEED` v) or slides; a sliding node's friction is -mu_d N u / |u|
  (Eq. 18, u the slip velocity), so the sliding rod's axial friction is
  sum mu_d N u_x / |u|, which splits into the normal force on sliding nodes,
  sum N / (w l), and their mean axial cosine; the stuck nodes carry what is left
  (static friction, at most mu_s N), with the inertia of the rod;
* the compressive force along the rod, EA times the elements' stretch.

Run: python docs/large_clearance.py [OUT.csv] [OUT.png] [--pipes=12,21.7,33.6] [--seed=0]
     (default docs/data/large-clearance-trace.csv, docs/images/large-clearance.png);
     prints the table at l_h - 1 cm. About a minute per pipe on this machine.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np

from sim.engine.run import Injection
from sim.model import Case
from sim.presets import paper_case
from sim.theory import predict

STEP_M = 2e-3
"""Injection between two looks at the state."""
STICK_SPEED = 0.02
"""A contact point slipping slower than this fraction of v sticks."""
AFTER_M = 0.02
"""Go on this far past l_h."""
PROFILE_BEFORE_M = 0.01
"""The force profile and the split of the force are taken this far before l_h."""


def slip_velocity(run: Injection) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per node from the first computed one: the contact normal force N (the last
    step's), the contact point's slip velocity (3, m) and the node's lateral
    position angle. The section's lab-frame spin is the mean of its elements'."""
    st = run.stepper
    i0 = st.i0
    x, v = st.state.x[:, i0:], st.state.v[:, i0:]
    scr = st.scratch
    normal = scr.normal[i0:].copy()
    ny, nz = scr.wall_n[0, i0:], scr.wall_n[1, i0:]
    w = scr.om_lab[:, i0:-1]  # elements i0 .. n-1
    wn = np.zeros((3, x.shape[1]))
    wn[:, :-1] += 0.5 * w
    wn[:, 1:] += 0.5 * w
    wn[:, 0] = w[:, 0]
    wn[:, -1] = w[:, -1]
    r = run.case.rod.radius_m
    arm = np.stack([np.zeros_like(ny), ny, nz]) * r  # centre to contact point
    u = v + np.cross(wn, arm, axis=0)
    theta = np.arctan2(x[1], -x[2])  # 0 at the bottom of the pipe
    return normal, u, theta


def axial_force(run: Injection) -> np.ndarray:
    """Compressive force in each computed element, EA (1 - stretch), N."""
    st = run.stepper
    i0 = st.i0
    x = st.state.x[:, i0:]
    stretch = np.sqrt(np.sum(np.diff(x, axis=1) ** 2, axis=0)) / st.props.l0[i0:]
    return -st.props.shear_k[2] * (stretch - 1.0)


def trace(case: Case) -> tuple[list[dict[str, float]], dict[str, object]]:
    """Inject `case` to 2 cm past l_h, looking every STEP_M; the rows and the
    profile (arc length from the injector, force, state) 1 cm before l_h."""
    run = Injection(case)
    rod, fr = case.rod, case.friction
    w, mu_d = rod.weight_per_length, fr.mu_dynamic_axial
    v = case.injection.speed_m_s
    el = case.numerics.element_length_m
    out: list[dict[str, float]] = []
    snaps: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    tip_prev, t_prev, k_prev = run.tip_x_m, run.t_s, 0
    while run.advance(STEP_M / v, v):
        l = run.length
        k = run.stepper.n_samples
        p = float(np.mean(run.stepper.out.force[k_prev:k])) if k > k_prev else math.nan
        tip, t = run.tip_x_m, run.t_s
        normal, u, theta = slip_velocity(run)
        speed = np.sqrt(np.sum(u * u, axis=0))
        contact = normal > 0
        slide = contact & (speed > STICK_SPEED * v)
        stick = contact & ~slide
        cos_ax = np.where(slide, u[0] / np.maximum(speed, 1e-300), 0.0)
        n_slide = float(np.sum(normal[slide]))
        f_ax_slide = mu_d * float(np.sum(normal * cos_ax))
        f_lat_slide = mu_d * float(
            np.sum(np.where(slide, np.hypot(u[1], u[2]) / np.maximum(speed, 1e-300), 0.0) * normal)
        )
        free = run.stepper.props.l0.size - run.stepper.i0
        squeeze = float(np.sum(axial_force(run))) * el / run.stepper.props.shear_k[2]
        s_free = free * el
        out.append({
            "l_m": l,
            "P_over_mu_w_l": p / (mu_d * w * l),
            "tip_speed_over_v": (tip - tip_prev) / (t - t_prev) / v,
            "N_total_over_w_l": float(np.sum(normal)) / (w * s_free),
            "N_sliding_over_w_l": n_slide / (w * s_free),
            "N_stuck_over_w_l": float(np.sum(normal[stick])) / (w * s_free),
            "mean_axial_cos_sliding": f_ax_slide / (mu_d * n_slide) if n_slide > 0 else math.nan,
            "F_axial_sliding_over_mu_w_l": f_ax_slide / (mu_d * w * l),
            "F_lateral_sliding_over_mu_w_l": f_lat_slide / (mu_d * w * l),
            "stuck_length_fraction": float(np.mean(stick)),
            "sliding_length_fraction": float(np.mean(slide)),
            "max_theta_deg": float(np.degrees(np.max(np.abs(theta)))),
            "shortening_mm": 1e3 * (l - tip),  # injected but not arrived at the tip
            "compression_mm": 1e3 * squeeze,  # of which the rod's axial strain
        })  # fmt: skip
        xs = run.stepper.state.x[:, run.stepper.i0 :] / case.dr_m
        snaps.append((l, axial_force(run), slide, stick, xs[1:].copy()))
        tip_prev, t_prev, k_prev = tip, t, k
        if run.l_h is not None and l >= run.l_h + AFTER_M:
            break
    l_h = run.l_h if run.l_h is not None else math.nan
    for r in out:
        r["l_h_m"] = l_h
    target = l_h - PROFILE_BEFORE_M
    best = min(snaps, key=lambda s: abs(s[0] - target))
    l_p, force, slide, stick, yz = best
    m = force.size
    s_elem = (np.arange(m) + 0.5) * el  # from the injector
    s_node = np.arange(m + 1) * el
    prof = {"l_m": l_p, "s_elem": s_elem, "force": force, "s_node": s_node,
            "slide": slide, "stick": stick, "yz": yz}  # fmt: skip
    return out, prof


def main(argv: list[str]) -> int:
    args = [a for a in argv if not a.startswith("--")]
    opts = dict(a.removeprefix("--").split("=", 1) for a in argv if a.startswith("--"))
    out_csv = Path(args[0]) if args else Path("docs/data/large-clearance-trace.csv")
    out_png = Path(args[1]) if len(args) > 1 else Path("docs/images/large-clearance.png")
    pipes = [float(d) * 1e-3 for d in opts.get("pipes", "12,21.7,33.6").split(",")]
    seed = int(opts.get("seed", "0"))
    traces: dict[float, tuple[list[dict[str, float]], dict[str, object]]] = {}
    for d in pipes:
        case = paper_case(d).with_overrides(
            {"numerics.seed": seed, "numerics.snapshot_rate_hz": 10.0}
        )
        traces[d] = trace(case)
        print(f"D = {d * 1e3:.1f} mm: l_h = {traces[d][0][0]['l_h_m']:.3f} m", flush=True)
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    with out_csv.open("w", newline="") as fh:
        cols = ["D_m", "seed", *traces[pipes[0]][0][0].keys()]
        wr = csv.DictWriter(fh, fieldnames=cols)
        wr.writeheader()
        for d, (rs, _) in traces.items():
            for r in rs:
                wr.writerow({"D_m": d, "seed": seed, **{k: f"{v:.5g}" for k, v in r.items()}})
    print(table(traces, pipes))
    figure(traces, pipes, out_png)
    return 0


def at(rs: list[dict[str, float]], l_m: float, half_m: float = 0.005) -> dict[str, float]:
    """The rows' means over |l - l_m| < half_m."""
    sel = [r for r in rs if abs(r["l_m"] - l_m) <= half_m]
    return {k: float(np.nanmean([r[k] for r in sel])) for k in sel[0]}


def stall(rs: list[dict[str, float]]) -> float:
    """l / l_h from which the tip's speed (1 cm mean) stays below v / 2 up to l_h."""
    l_h = rs[0]["l_h_m"]
    before = [r for r in rs if r["l_m"] <= l_h]
    tip = np.convolve([r["tip_speed_over_v"] for r in before], np.ones(5) / 5, mode="same")
    k = len(before)
    while k > 0 and tip[k - 1] < 0.5:
        k -= 1
    return before[k]["l_m"] / l_h if k < len(before) else math.nan


def table(traces: dict, pipes: list[float]) -> str:
    lines = [
        "| D mm | l_h (m) | l_h / Eq. 7 | P / (mu w l) | tip speed / v | N / (w l) | on sliding nodes | "
        "their axial cos | sliding axial friction / (mu w l) | lateral / (mu w l) | rod stuck | sliding | "
        "tip behind (mm) | of which strain (mm) | tip below v / 2 from l / l_h |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for d in pipes:
        rs, _ = traces[d]
        l_h = rs[0]["l_h_m"]
        a = at(rs, l_h - PROFILE_BEFORE_M)
        th = predict(paper_case(d))
        lines.append(
            f"| {d * 1e3:.1f} | {l_h:.3f} | {l_h / th['l_h']:.2f} | {a['P_over_mu_w_l']:.2f} | "
            f"{a['tip_speed_over_v']:.2f} | {a['N_total_over_w_l']:.2f} | {a['N_sliding_over_w_l']:.2f} | "
            f"{a['mean_axial_cos_sliding']:.2f} | {a['F_axial_sliding_over_mu_w_l']:.2f} | "
            f"{a['F_lateral_sliding_over_mu_w_l']:.2f} | {100 * a['stuck_length_fraction']:.0f} % | "
            f"{100 * a['sliding_length_fraction']:.0f} % | {a['shortening_mm']:.1f} | "
            f"{a['compression_mm']:.1f} | {stall(rs):.2f} |"
        )
    return "\n".join(lines)


def figure(traces: dict, pipes: list[float], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.4))
    for d in pipes:
        rs, _ = traces[d]
        l = np.array([r["l_m"] for r in rs])
        l_h = rs[0]["l_h_m"]
        x = l / l_h
        line = ax[0].plot(x, [r["P_over_mu_w_l"] for r in rs], lw=1, label=f"D = {d * 1e3:.1f} mm")[
            0
        ]
        ax[0].plot(
            x, [r["F_axial_sliding_over_mu_w_l"] for r in rs], ":", lw=1, color=line.get_color()
        )
        tip = np.array([r["tip_speed_over_v"] for r in rs])
        k = 5
        smooth = np.convolve(tip, np.ones(k) / k, mode="same")
        ax[1].plot(x, smooth, lw=1, color=line.get_color(), label=f"D = {d * 1e3:.1f} mm")
    ax[0].axhline(1.0, color="k", lw=0.8)
    ax[0].set_ylim(0, 1.6)
    ax[0].set_xlim(0.5, 1.04)
    ax[1].set_xlim(0.5, 1.04)
    ax[0].set_xlabel("l / l_h")
    ax[0].set_ylabel("P / (mu w l)  (dotted: sliding nodes' axial friction)")
    ax[0].legend(fontsize=8)
    ax[0].set_title("force against Eq. 6")
    ax[1].axhline(1.0, color="k", lw=0.8)
    ax[1].set_xlabel("l / l_h")
    ax[1].set_ylabel("tip speed / v (1 cm mean)")
    ax[1].set_title("the tip")
    ax[1].legend(fontsize=8)
    d = pipes[-1]
    _, prof = traces[d]
    s_e, force = prof["s_elem"], prof["force"]
    case = paper_case(d)
    w, mu = case.rod.weight_per_length, case.friction.mu
    l_p = float(prof["l_m"])
    ax[2].plot(s_e, 1e3 * force, "k", lw=1, label="compressive force in the rod")
    ax[2].plot([0, l_p], [1e3 * mu * w * l_p, 0], "k--", lw=0.8, label="Eq. 6: mu w (l - s)")
    s_n = prof["s_node"]
    top = 1e3 * max(np.max(force), mu * w * l_p) * 1.1
    ax[2].fill_between(s_n, 0, top, where=prof["slide"], color="tab:orange", alpha=0.25, lw=0,
                       label="sliding on the wall", step="mid")  # fmt: skip
    ax[2].fill_between(s_n, 0, top, where=prof["stick"], color="tab:blue", alpha=0.25, lw=0,
                       label="stuck", step="mid")  # fmt: skip
    ax2 = ax[2].twinx()
    ax2.plot(s_n, prof["yz"][0], color="tab:green", lw=0.8, label="y / dr (side)")
    ax2.plot(s_n, prof["yz"][1], color="tab:purple", lw=0.8, label="z / dr (height)")
    ax2.set_ylim(-1.05, 3.2)
    ax2.set_ylabel("position in the pipe / dr")
    ax2.legend(fontsize=7, loc="center right")
    ax[2].set_xlabel("arc length from the injector s (m)")
    ax[2].set_ylabel("force (mN)")
    ax[2].set_ylim(0, top)
    ax[2].set_title(
        f"D = {d * 1e3:.1f} mm, l = {l_p:.3f} m ({PROFILE_BEFORE_M * 100:.0f} cm before l_h)"
    )
    ax[2].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
