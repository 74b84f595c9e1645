"""A figure of your own from a sweep, notebook style (docs/api.md): F_s per generation for each
selection method, the median and the interquartile range over the method's runs, one panel per
condition (task, swarm size, run length, loss, and any other key that varies).

    python docs/examples/custom_figure.py SWEEP_DIR OUT.png

SWEEP_DIR is a directory of finished runs (`swarmevo experiment --out SWEEP_DIR`, or any run
directories); OUT.png is written. Copy this file and change what it draws.
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import swarmevo  # noqa: E402


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python docs/examples/custom_figure.py SWEEP_DIR OUT.png", file=sys.stderr)
        return 2
    sweep = swarmevo.load_sweep(Path(argv[0]))
    fs = sweep.swarm_fitness  # one row per run and generation: condition, selection, run, F_s
    conditions = list(dict.fromkeys(zip(*(fs[k].tolist() for k in sweep.keys), strict=True)))

    fig, axes = plt.subplots(1, len(conditions), figsize=(5.5 * len(conditions), 3.8),
                             squeeze=False)
    for ax, condition in zip(axes[0], conditions, strict=True):
        rows = fs.where(dict(zip(sweep.keys, condition, strict=True)))
        for method in dict.fromkeys(rows["selection"].tolist()):
            mine = rows.where(selection=method)
            runs = [mine.where(run=r)["swarm_fitness"] for r in dict.fromkeys(mine["run"].tolist())]
            horizon = min(len(r) for r in runs)  # generations every run of the method completed
            series = np.array([r[:horizon] for r in runs])
            q1, median, q3 = np.percentile(series, [25, 50, 75], axis=0)
            generation = np.arange(horizon)
            line, = ax.plot(generation, median, marker="o", markersize=3,
                            label=f"{method} ({len(runs)} runs)")
            ax.fill_between(generation, q1, q3, color=line.get_color(), alpha=0.2)
        ax.set_title(", ".join(f"{k} {v}" for k, v in zip(sweep.keys, condition, strict=True)),
                     fontsize="small")
        ax.set_xlabel("generation")
        ax.set_ylabel("F_s (median, IQR)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(argv[1], dpi=110)
    plt.close(fig)
    print(argv[1])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
