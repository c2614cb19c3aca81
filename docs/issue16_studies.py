"""The README's tables and figures for issue 16's items 1 (twist, shear and stretch:
the Kirchhoff limit), 3 (the force before l_h at large clearance) and 5 (lock-up
against Eq. 9, with and without material damping), from the results of the
`kirchhoff`, `kirchhoff-d21`, `large-clearance`, `lockup-damping`,
`lockup-damping-d6.6`, `lockup-damping-d33.6`, `lockup-damping-elements`,
`lockup-pinned-imperfection`, `lockup-pinned-imperfection-long`,
`imperfection-pinned-pipes-damped` and `imperfection-pinned-pipes-ri1` studies
(`lockup study NAME --workers 1 --out docs/data/NAME.csv`), and of `imperfection-pipes` and `pinned-pipes` (no
imperfection) for the force before l_h at every pipe.

Run: python docs/issue16_studies.py [DATA_DIR] [IMAGE_DIR]
     (default docs/data, docs/images); prints the tables, draws kirchhoff.png and
     lockup-damping.png.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
from imperfection_study import f, grouped, onset_rows, rows

from sim.engine.symptoms import ROTATION_WARM_UP_M
from sim.model import G_STANDARD

L_L_EXPERIMENT_D12_M = 0.75
"""Section 5.1, D = 12 mm: the experiments' lock-up length (the tip stops)."""
L_H_EXPERIMENT_D12_M = 0.55
"""Section 5.1, D = 12 mm: the experiments' helical initiation length."""

STIFFNESS_KEYS = (
    ("numerics.shear_stiffness_scale", "GA"),
    ("numerics.axial_stiffness_scale", "EA"),
    ("numerics.twist_stiffness_scale", "GJ"),
    ("numerics.rotary_inertia_scale", "rotary inertia"),
)


def mean(group: list[dict[str, str]], key: str) -> float:
    vals = [f(r, key) for r in group]
    return float(np.nanmean(vals)) if any(math.isfinite(v) for v in vals) else math.nan


def spread(group: list[dict[str, str]], key: str) -> str:
    vals = [f(r, key) for r in group if math.isfinite(f(r, key))]
    return f"{min(vals):.3f}-{max(vals):.3f}" if vals else "-"


def weight_mu(r: dict[str, str]) -> float:
    """mu w of the paper's rod (the rows give d and mu; rho from the rod's preset)."""
    from sim.presets import PAPER_ROD

    return f(r, "mu") * PAPER_ROD.density_kg_m3 * G_STANDARD * math.pi / 4 * f(r, "d_m") ** 2


def kirchhoff_label(params: dict[str, object]) -> str:
    parts = [
        f"{name} x {params[k]:g}" for k, name in STIFFNESS_KEYS if k in params and params[k] != 1.0
    ]
    return ", ".join(parts) if parts else "baseline (the rod's GA, EA, GJ)"


bands: dict[float, tuple[float, float]] = {}
"""Per pipe, the baseline seeds' range of l_h around their mean, %."""


def kirchhoff(data: Path) -> dict[float, list[tuple[dict[str, object], float, float]]]:
    """Prints the table; (params, mean l_h, delta %) per pipe."""
    out: dict[float, list[tuple[dict[str, object], float, float]]] = {}
    for name in ("kirchhoff", "kirchhoff-d21"):
        rs = rows(data / f"{name}.csv")
        if not rs:
            continue
        d = f(rs[0], "D_m")
        print(f"\n## {name}: D = {d * 1e3:.1f} mm, 3 seeds\n")
        print(
            "| stiffened (x factor) | runs | l_h mean (m) | range | delta | dt (us) | P_h 10 mm before (mN) |"
        )
        print("|---|---|---|---|---|---|---|")
        base = None
        entries = []
        for (key,), group in grouped(rs).items():
            params = {k: v for k, v in json.loads(key).items()}
            lh = mean(group, "l_h_m")
            if kirchhoff_label(params).startswith("baseline"):
                base = lh
            entries.append((params, group, lh))

        def order(entry: tuple[dict[str, object], list[dict[str, str]], float]) -> tuple:
            p = entry[0]
            label = kirchhoff_label(p)
            return (not label.startswith("baseline"), "numerics.twist_stiffness_scale" in p,
                    len(p), label)  # fmt: skip

        for params, group, lh in sorted(entries, key=order):
            pct = 100 * (lh / base - 1) if base else math.nan
            print(f"| {kirchhoff_label(params)} | {len(group)} | {lh:.3f} | {spread(group, 'l_h_m')} | "
                  f"{pct:+.1f} % | {1e6 * mean(group, 'dt_s'):.1f} | "
                  f"{1e3 * mean(group, 'P_h_before_n'):.1f} |")  # fmt: skip
            out.setdefault(d, []).append((params, lh, pct))
            if kirchhoff_label(params).startswith("baseline"):
                vals = [f(r, "l_h_m") for r in group]
                bands[d] = (100 * (min(vals) / lh - 1), 100 * (max(vals) / lh - 1))
        errors = [r for r in _all_rows(data / f"{name}.csv") if r.get("error")]
        for r in errors:
            print(f"\n{r['params']}: {r['error']}")
    return out


def _all_rows(path: Path) -> list[dict[str, str]]:
    import csv

    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def large_clearance(data: Path) -> None:
    """The force before l_h over mu w l_h, at every pipe and at D = 33.6 mm by choice."""
    print("\n## The force in the 10 mm before l_h against Eq. 6, and Eq. 7 taken apart\n")
    print("l_h / Eq. 7 = (P before l_h / Eq. 3) / alpha, alpha = P before l_h / (mu w l_h)\n")
    print("| injector | D mm | runs | l_h (m) | l_h / Eq. 7 | alpha = P / (mu w l_h) | P / Eq. 3 |")
    print("|---|---|---|---|---|---|---|")
    for label, name, key in (("clamped", "imperfection-pipes.csv", "numerics.imperfection_curvature_1_m"),
                             ("pinned", "pinned-pipes.csv", None)):  # fmt: skip
        rs = rows(data / name)
        if key is not None:
            rs = [r for r in rs if json.loads(r["params"]).get(key, 0.0) == 0.0]
        for (d,), group in sorted(grouped(rs, "pipe.inner_diameter_m").items()):
            lh = mean(group, "l_h_m")
            alpha = mean(group, "P_h_before_n") / (weight_mu(group[0]) * lh)
            p3 = mean(group, "P_h_before_n") / f(group[0], "P_h_theory_n")
            print(f"| {label} | {d * 1e3:.1f} | {len(group)} | {lh:.3f} | "
                  f"{lh / f(group[0], 'l_h_theory_m'):.2f} | {alpha:.2f} | {p3:.2f} |")  # fmt: skip
    rs = rows(data / "large-clearance.csv")
    if not rs:
        return
    print("\n## large-clearance: D = 33.6 mm, 3 seeds\n")
    print("| choice | runs | l_h (m) | range | l_h / Eq. 7 | alpha = P / (mu w l_h) | P / Eq. 3 |")
    print("|---|---|---|---|---|---|---|")
    for (key,), group in grouped(rs).items():
        params = json.loads(key)
        label = ", ".join(f"{k.split('.', 1)[1]} = {v}" for k, v in params.items())
        if params == {"friction.dynamic": 0.54}:
            label = "baseline: mu = 0.54 static and dynamic, clamped, v = 0.1 m/s"
        lh = mean(group, "l_h_m")
        alpha = float(
            np.nanmean([f(r, "P_h_before_n") / (weight_mu(r) * f(r, "l_h_m")) for r in group])
        )
        p3 = mean(group, "P_h_before_n") / f(group[0], "P_h_theory_n")
        print(f"| {label} | {len(group)} | {lh:.3f} | {spread(group, 'l_h_m')} | "
              f"{lh / f(group[0], 'l_h_theory_m'):.2f} | {alpha:.2f} | {p3:.2f} |")  # fmt: skip


def lockup(data: Path) -> list[tuple[float, float, list[dict[str, str]], list[dict[str, str]]]]:
    """Prints the table; (D, tau, finished rows, all rows) per group."""
    all_rs = _all_rows(data / "lockup-damping.csv")
    d33 = _all_rows(data / "lockup-damping-d33.6.csv")
    if d33:  # there the 5 cm overrun ends the runs before the first self-contact
        all_rs = [r for r in all_rs if f(r, "D_m") != 0.0336] + d33
    all_rs += _all_rows(data / "lockup-damping-d6.6.csv")
    if not all_rs:
        return []
    print("\n## lockup-damping: l_l against Eq. 9, 3 seeds (rod-rod contact on; D = 6.6 mm: off)\n")
    print("| D mm | tau (ms) | runs | l_h (m) | l_l first self-contact (m) | l_l tip stop (m) | Eq. 9 (m) | "
          "self-contact / Eq. 9 | tip stop / Eq. 9 | (l_l - l_h) / (Eq. 9 - Eq. 7) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    out = []
    g: dict[tuple[float, float, bool], list[dict[str, str]]] = {}
    for r in all_rs:
        p = json.loads(r["params"])
        key = (f(r, "D_m"), float(p.get("numerics.material_damping_s", 0.0)),
               bool(p.get("numerics.self_contact", True)))  # fmt: skip
        g.setdefault(key, []).append(r)
    for (d, tau, sc), group in sorted(g.items()):
        ok = [r for r in group if not r.get("error") or r.get("l_l_self_contact_m")]
        eq9, eq7 = f(group[0], "l_l_theory_m"), f(group[0], "l_h_theory_m")
        lh, ls, lt = mean(ok, "l_h_m"), mean(ok, "l_l_self_contact_m"), mean(ok, "l_l_tip_stop_m")
        grow = (ls - lh) / (eq9 - eq7) if ok else math.nan
        note = "" if sc else " (no rod-rod forces)"
        runs = f"{len(ok)} of {len(group)}"
        if not ok:
            print(
                f"| {d * 1e3:.1f}{note} | {1e3 * tau:g} | {runs} | - | - | - | {eq9:.3f} | - | - | - |"
            )
        else:
            print(f"| {d * 1e3:.1f}{note} | {1e3 * tau:g} | {runs} | {lh:.3f} | {ls:.3f} ({spread(ok, 'l_l_self_contact_m')}) | "
                  f"{lt:.3f} | {eq9:.3f} | {ls / eq9:.2f} | {lt / eq9:.2f} | {grow:.2f} |")  # fmt: skip
        out.append((d, tau, ok, group))
    errors = {r["error"].split(":")[0] for r in all_rs if r.get("error")}
    failed = [r for r in all_rs if r.get("error")]
    if failed:
        print(f"\n{len(failed)} runs stopped: " + "; ".join(sorted(errors)))
        for r in failed:
            p = json.loads(r["params"])
            print(f"  D = {f(r, 'D_m') * 1e3:.1f} mm, tau = {1e3 * p.get('numerics.material_damping_s', 0):g} ms, "
                  f"seed {r['seed']}: {r['error'][:160]}")  # fmt: skip
    return out


def lockup_elements(data: Path) -> None:
    """Damping's effect on lock-up at 5 and 2.5 mm elements (D = 12, 14 mm)."""
    fine = rows(data / "lockup-damping-elements.csv")
    if not fine:
        return
    coarse = rows(data / "lockup-damping.csv")
    print("\n## lockup-damping-elements: 5 against 2.5 mm elements, 3 seeds\n")
    print("| D mm | tau (ms) | element (mm) | l_h (m) | l_l first self-contact (m) | l_l tip stop (m) | "
          "self-contact: damping's change |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for d in sorted({f(r, "D_m") for r in fine}):
        for el, rs in ((5.0, coarse), (2.5, fine)):
            base = math.nan
            for tau in (0.0, 3e-3):
                g = [r for r in rs if f(r, "D_m") == d
                     and float(json.loads(r["params"]).get("numerics.material_damping_s", 0.0)) == tau]  # fmt: skip
                if not g:
                    continue
                ls = mean(g, "l_l_self_contact_m")
                if tau == 0.0:
                    base = ls
                change = f"{100 * (ls / base - 1):+.1f} %" if tau > 0 else ""
                print(f"| {d * 1e3:.1f} | {1e3 * tau:g} | {el:g} | {mean(g, 'l_h_m'):.3f} | {ls:.3f} "
                      f"({spread(g, 'l_l_self_contact_m')}) | {mean(g, 'l_l_tip_stop_m'):.3f} | {change} |")  # fmt: skip


def pinned_damped(data: Path) -> None:
    """The pinned, wavy rod across the pipes: rotary inertia x 4 against tau = 3 ms."""
    damped = onset_rows(data / "imperfection-pinned-pipes-damped.csv")
    if not damped:
        return
    heavy = [r for r in onset_rows(data / "imperfection-pinned-pipes.csv")
             if json.loads(r["params"]).get("numerics.imperfection_curvature_1_m") == 5.6]  # fmt: skip
    print("\n## imperfection-pinned-pipes-damped: pinned, 5.6 1/m rms, 5 seeds: rotary inertia x 4 "
          "(imperfection-pinned-pipes) against tau = 3 ms\n")  # fmt: skip
    print("| D mm | x 4: l_h (m) | l_h / Eq. 21 | tau = 3 ms: runs | l_h (m) | range | l_h / Eq. 21 | "
          "P_h 10 mm before (mN) | Eq. 3 (mN) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for d in sorted({f(r, "D_m") for r in damped}):
        a = [r for r in heavy if f(r, "D_m") == d]
        b = [r for r in damped if f(r, "D_m") == d]
        lam, eq21 = f(b[0], "lambda_m"), f(b[0], "l_h_bar_eq21")
        la, lb = mean(a, "l_h_m"), mean(b, "l_h_m")
        print(f"| {d * 1e3:.1f} | {la:.3f} | {la / lam / eq21:.2f} | {len(b)} | {lb:.3f} | "
              f"{spread(b, 'l_h_m')} | {lb / lam / eq21:.2f} | {1e3 * mean(b, 'P_h_before_n'):.1f} | "
              f"{1e3 * f(b[0], 'P_h_theory_n'):.1f} |")  # fmt: skip


def pinned_own_inertia(data: Path) -> None:
    """The pinned, wavy rod across the pipes at the rod's own rotary inertia, undamped:
    is rotary inertia x 4 still needed now that the guide gets the upstream couple?"""
    runs = _all_rows(data / "imperfection-pinned-pipes-ri1.csv")
    if not runs:
        return
    print("\n## imperfection-pinned-pipes-ri1: pinned, 5.6 1/m rms, rotary inertia x 1, no damping, "
          "5 seeds\n")  # fmt: skip
    print("| D mm | runs | reach l_h | l_h (m) | stopped by the spurious-rotation check at l (m) |")
    print("|---|---|---|---|---|")
    for d in sorted({f(r, "D_m") for r in runs}):
        g = [r for r in runs if f(r, "D_m") == d]
        ok = [r for r in g if not r.get("error")]
        stops = sorted(
            float(r["error"].split("injected length ")[1].split(" m")[0])
            for r in g
            if "injected length" in r.get("error", "")
        )
        lh = (
            ", ".join(
                f"{f(r, 'l_h_m'):.3f}"
                + (" (start-up flip)" if f(r, "l_h_m") < ROTATION_WARM_UP_M else "")
                for r in ok
            )
            or "-"
        )
        st = ", ".join(f"{x:.3f}" for x in stops) or "-"
        print(f"| {d * 1e3:.1f} | {len(g)} | {len(ok)} | {lh} | {st} |")


def pinned_lockup(data: Path) -> None:
    """Lock-up at D = 12 mm, pinned, with the imperfection that gives the experiments' l_h."""
    short = _all_rows(data / "lockup-pinned-imperfection.csv")
    long = _all_rows(data / "lockup-pinned-imperfection-long.csv")
    if not short:
        return
    print(
        "\n## lockup-pinned-imperfection: D = 12 mm, pinned, 5.6 1/m rms, rotary inertia x 4, 5 seeds\n"
    )
    print("| tau (ms) | l_h (m) | l_l tip stop (m) | l_l first self-contact (m, -long) | runs with one | "
          "(tip stop - l_h) (m) |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for tau in sorted(
        {float(json.loads(r["params"])["numerics.material_damping_s"]) for r in short}
    ):

        def sel(rs: list[dict[str, str]], tau: float = tau) -> list[dict[str, str]]:
            return [
                r
                for r in rs
                if float(json.loads(r["params"])["numerics.material_damping_s"]) == tau
            ]

        a, b = sel(short), [r for r in sel(long) if r.get("l_l_self_contact_m")]
        lh, lt = mean(a, "l_h_m"), mean(a, "l_l_tip_stop_m")
        ls = (
            f"{mean(b, 'l_l_self_contact_m'):.3f} ({spread(b, 'l_l_self_contact_m')})" if b else "-"
        )
        print(f"| {1e3 * tau:g} | {lh:.3f} ({spread(a, 'l_h_m')}) | {lt:.3f} ({spread(a, 'l_l_tip_stop_m')}) | "
              f"{ls} | {len(b)} of {len(sel(long))} | {lt - lh:.3f} |")  # fmt: skip
    for r in long:
        if r.get("error"):
            p = json.loads(r["params"])
            print(f"  -long, tau = {1e3 * p['numerics.material_damping_s']:g} ms, seed {r['seed']}: "
                  f"{r['error'][:120]}")  # fmt: skip


def figures(kir: dict, lock: list, images: Path, data: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if kir:
        fig, ax = plt.subplots(1, 1, figsize=(9.6, 4.2))
        markers = {"GA": "o", "EA": "s", "GJ": "^"}
        for d, entries in sorted(kir.items()):
            color = "tab:blue" if d < 0.015 else "tab:red"
            if d in bands:
                ax.axhspan(*bands[d], color=color, alpha=0.12, lw=0)
            for k, name in STIFFNESS_KEYS[:3]:
                pts = sorted(
                    {(1.0, 0.0)} | {(float(p[k]), pct) for p, _, pct in entries if set(p) == {k}}
                )
                if len(pts) > 1:
                    ax.plot(*zip(*pts, strict=True), marker=markers[name], color=color, lw=1,
                            label=f"{name}, D = {d * 1e3:.1f} mm")  # fmt: skip
            for p, _, pct in entries:
                if p.get("numerics.rotary_inertia_scale", 1.0) != 1.0:
                    ax.plot(float(p["numerics.shear_stiffness_scale"]), pct, "x", color=color, ms=9,
                            label=f"GA and rotary inertia x 100, D = {d * 1e3:.1f} mm")  # fmt: skip
                if (
                    p.get("numerics.axial_stiffness_scale", 1.0) != 1.0
                    and "numerics.shear_stiffness_scale" in p
                ):
                    ga, ea = (
                        p["numerics.shear_stiffness_scale"],
                        p["numerics.axial_stiffness_scale"],
                    )
                    ax.plot(float(ga), pct, "*", color=color, ms=11,
                            label=f"GA x {ga:g} and EA x {ea:g}, D = {d * 1e3:.1f} mm")  # fmt: skip
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("stiffness factor (1: the rod)")
        ax.set_ylabel("change of l_h (%), mean of 3 seeds (band: their range)")
        ax.set_title("towards the Kirchhoff rod: GA, EA, GJ one at a time")
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
        fig.tight_layout()
        fig.savefig(images / "kirchhoff.png", dpi=110)
        print(f"wrote {images / 'kirchhoff.png'}")
    if lock:
        fig, ax = plt.subplots(1, 2, figsize=(12, 4.4))
        colors = {0.0: "tab:blue", 0.003: "tab:orange", 0.01: "tab:green"}
        eq = {}
        for _d, tau, ok, group in lock:
            lam = f(group[0], "lambda_m")
            xi = f(group[0], "xi_dr")
            eq[xi] = (f(group[0], "l_l_theory_m") / lam, f(group[0], "l_h_theory_m") / lam)
            c = colors.get(round(tau, 4), "k")
            off = {0.0: -1, 0.003: 0, 0.01: 1}.get(round(tau, 4), 0) * 0.0007
            sc = json.loads(group[0]["params"]).get("numerics.self_contact", True)
            mk = "o" if sc else "s"
            for r in ok:
                ls, lt, lh = f(r, "l_l_self_contact_m"), f(r, "l_l_tip_stop_m"), f(r, "l_h_m")
                ax[0].plot(xi + off, ls / lam, mk, color=c, ms=5, mfc=c)
                if math.isfinite(lt):
                    ax[0].plot(xi + off, lt / lam, "o", color=c, ms=5, mfc="none")
                eq9, eq7 = f(r, "l_l_theory_m"), f(r, "l_h_theory_m")
                ax[1].plot(xi + off, (ls - lh) / (eq9 - eq7), mk, color=c, ms=5)
            if abs(f(group[0], "D_m") - 0.012) < 1e-6 and tau == 0.0:
                exp = (L_L_EXPERIMENT_D12_M / lam, (L_L_EXPERIMENT_D12_M - L_H_EXPERIMENT_D12_M)
                       / (f(group[0], "l_l_theory_m") - f(group[0], "l_h_theory_m")))  # fmt: skip
                ax[0].plot(xi, exp[0], "k*", ms=12, label="experiment, D = 12 mm (section 5.1)")
                ax[1].plot(xi, exp[1], "k*", ms=12, label="experiment, D = 12 mm (section 5.1)")
        for r in rows(data / "lockup-pinned-imperfection.csv"):
            tau = round(float(json.loads(r["params"])["numerics.material_damping_s"]), 4)
            lam, xi = f(r, "lambda_m"), f(r, "xi_dr")
            c = colors.get(tau, "k")
            ax[0].plot(xi - 0.0014, f(r, "l_l_tip_stop_m") / lam, "v", color=c, mfc="none", ms=6)
            grow = (f(r, "l_l_tip_stop_m") - f(r, "l_h_m")) / (
                f(r, "l_l_theory_m") - f(r, "l_h_theory_m")
            )
            ax[1].plot(xi - 0.0014, grow, "v", color=c, mfc="none", ms=6)
        for a in ax:
            a.plot([], [], "kv", mfc="none", label="tip stop, pinned, 5.6 1/m rms (D = 12 mm)")
        xs = sorted(eq)
        ax[0].plot(xs, [eq[x][0] for x in xs], "k-", lw=1, label="Eq. 9")
        ax[0].plot(xs, [eq[x][1] for x in xs], "k:", lw=1, label="Eq. 7 (l_h)")
        for tau, c in colors.items():
            ax[0].plot([], [], "o", color=c, label=f"tau = {1e3 * tau:g} ms")
        ax[0].plot([], [], "ko", mfc="k", label="first self-contact")
        ax[0].plot([], [], "ko", mfc="none", label="tip stop")
        ax[0].plot([], [], "ks", label="first self-contact, no rod-rod forces (D = 6.6 mm)")
        ax[0].set_xscale("log")
        ax[0].set_yscale("log")
        ax[0].set_xlabel("xi_dr = dr / lambda")
        ax[0].set_ylabel("l_l / lambda")
        ax[0].set_title("lock-up against Eq. 9 (5 mm elements; clamped unless marked)")
        ax[0].legend(fontsize=7)
        ax[1].axhline(1, color="k", lw=0.8)
        ax[1].set_xscale("log")
        ax[1].set_xlabel("xi_dr = dr / lambda")
        ax[1].set_ylabel("(l_l - l_h) / (Eq. 9 - Eq. 7)")
        ax[1].set_title("the helical phase's length against the theory's")
        ax[1].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(images / "lockup-damping.png", dpi=110)
        print(f"wrote {images / 'lockup-damping.png'}")


def main(argv: list[str]) -> int:
    data = Path(argv[1]) if len(argv) > 1 else Path("docs/data")
    images = Path(argv[2]) if len(argv) > 2 else Path("docs/images")
    kir = kirchhoff(data)
    large_clearance(data)
    lock = lockup(data)
    lockup_elements(data)
    pinned_lockup(data)
    pinned_damped(data)
    pinned_own_inertia(data)
    figures(kir, lock, images, data)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
