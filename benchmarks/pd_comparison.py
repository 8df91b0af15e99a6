"""The controllers of `ejnea track` side by side on the bundled LWR (issue 17).

    python benchmarks/pd_comparison.py [--figure docs/pd_comparison.png]

Runs trajectories/lwr_rest_to_rest.yaml on robots/kuka_lwr.yaml with the motor-side PD
(kp 2000 N m/rad, kd 60 N m s/rad) and each feedforward (elastic, rigid, none), and with
the seed's feedback linearization (poles 20): against the exact model, a plant with every
link 10 % heavier, and (exact model) a 1 kHz sampled controller.  Prints the largest
|q_d - q| of each run (or where it diverged) as the README's table, and draws the figure:
max over joints of |e(t)| for each controller, exact model and heavier plant.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]

import ejnea_cli as ej                                       # noqa: E402
from ejnea_cli.control import PD, Diverged, Gains, run       # noqa: E402

LWR = ROOT / "robots" / "kuka_lwr.yaml"
TRAJ = ROOT / "trajectories" / "lwr_rest_to_rest.yaml"
CONTROLLERS = {"pd, elastic": PD(2000.0, 60.0, "elastic"), "pd, rigid": PD(2000.0, 60.0, "rigid"),
               "pd, none": PD(2000.0, 60.0, "none"), "fl, poles 20": Gains.from_poles(20.0, 7)}
CASES = {"exact model": {}, "10 % heavier links": {"plant": "heavier"},
         "exact model, 1 kHz": {"control_period": 1e-3}}


def heavier():
    spec = yaml.safe_load(LWR.read_text())
    for j in spec["joints"]:
        j["link"]["mass"] *= 1.1
    return ej.load_robot(spec)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--figure", help="PNG to draw")
    args = ap.parse_args()
    robot, traj = ej.load_robot(LWR), ej.load_trajectory(TRAJ)
    plants = {"heavier": heavier()}
    runs = {}
    for case, kw in CASES.items():
        kw = {k: plants.get(v, v) if k == "plant" else v for k, v in kw.items()}
        for name, gains in CONTROLLERS.items():
            try:
                res, where = run(robot, traj, gains, **kw), None
            except Diverged as d:
                res, where = d.result, d.t
            runs[case, name] = res, where
    print("| controller | " + " | ".join(CASES) + " |")
    print("|---|" + "---|" * len(CASES))
    for name in CONTROLLERS:
        cells = []
        for case in CASES:
            res, where = runs[case, name]
            cells.append(f"diverged at {where:.3g} s" if where is not None else
                         f"{np.abs(res.e).max():.2g} rad")
        print(f"| {name} | " + " | ".join(cells) + " |")
    if args.figure:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, case in zip(axes, list(CASES)[:2]):
            for name in CONTROLLERS:
                res, where = runs[case, name]
                label = name + (f" (diverged at {where:.3g} s)" if where is not None else "")
                ax.semilogy(res.t, np.maximum(np.abs(res.e).max(axis=1), 1e-16), label=label)
            ax.set_title(f"KUKA LWR, {case}")
            ax.set_xlabel("t, s")
            ax.grid(True, which="major", alpha=0.4)
        axes[0].set_ylabel(r"$\max_j |q_{d,j} - q_j|$, rad")
        axes[0].set_ylim(1e-16, 10)
        axes[1].legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        fig.savefig(args.figure, dpi=90)


if __name__ == "__main__":
    sys.exit(main())
