"""Learning curves of one or more run folders: mean over seeds with a min-max band."""

from __future__ import annotations

import pathlib
from typing import Optional, Sequence, Tuple

import numpy as np

from netm_jax.logger import has_metrics, read_metrics
from netm_jax.validation import ConfigError

PANELS = (("reward", "episode reward", 1.0), ("accuracy", "accuracy (%)", 100.0), ("safe_rate", "safe rate (%)", 100.0))


def _smooth(x: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or x.shape[-1] < window:
        return x
    kernel = np.ones(window) / window
    return np.stack([np.convolve(row, kernel, mode="valid") for row in x])


def band(ax, values: np.ndarray, smooth: int, label: str, color=None) -> None:
    """One learning curve on ``ax``: the mean over seeds of ``values`` (seeds, episodes), smoothed
    by a moving average, with the seeds' min-max band."""
    y = _smooth(values, smooth)
    x = np.arange(y.shape[1]) + (smooth if y.shape[1] < values.shape[1] else 1)
    (line,) = ax.plot(x, y.mean(axis=0), label=f"{label} ({y.shape[0]} seeds)", color=color)
    ax.fill_between(x, y.min(axis=0), y.max(axis=0), alpha=0.2, color=line.get_color())


def plot_runs(
    run_dirs: Sequence[str],
    out: Optional[str] = None,
    smooth: int = 10,
    labels: Optional[Sequence[str]] = None,
    seed_ranges: Optional[Sequence[Optional[Tuple[int, int]]]] = None,
) -> str:
    """``seed_ranges``: per run, (first, end) of the seeds to draw (a group of a sweep), or None for all."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # Past matplotlib's ten default colours two curves would share one: tab20 keeps them apart.
    colors = plt.get_cmap("tab20").colors if len(run_dirs) > 10 else [None] * len(run_dirs)
    legend_rows = -(-len(run_dirs) // 3) if len(run_dirs) > 6 else 0  # many curves: the legend below the panels
    fig, axes = plt.subplots(1, 3, figsize=(15, 4 + 0.25 * legend_rows))
    for i, run in enumerate(run_dirs):
        if not has_metrics(run):
            raise ConfigError(f"{run!r} has no metrics.jsonl (not a run folder)")
        m = read_metrics(run)
        if seed_ranges and seed_ranges[i] is not None:
            m = {k: v[seed_ranges[i][0] : seed_ranges[i][1]] for k, v in m.items()}
        label = labels[i] if labels else pathlib.Path(run).name
        for ax, (key, title, scale) in zip(axes, PANELS):
            band(ax, scale * m[key], smooth, label, colors[i % len(colors)])
            ax.set_title(title)
            ax.set_xlabel("episode")
    if legend_rows:
        fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=3, fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, 0.25 * legend_rows / (4 + 0.25 * legend_rows) + 0.02, 1, 1))
    else:
        axes[0].legend(fontsize=8)
        fig.tight_layout()
    return _save(fig, out or str(pathlib.Path(run_dirs[0]) / "curves.png"))


def _save(fig, out: str) -> str:
    """Write ``fig`` as ``out`` (a PNG where the name has no suffix) and close it; the path written."""
    import matplotlib.pyplot as plt

    if not pathlib.Path(out).suffix:  # matplotlib would write FILE.png: say so, and write that
        out += ".png"
    try:
        pathlib.Path(out).parent.mkdir(parents=True, exist_ok=True)  # as `netm-jax demos --out` does
        fig.savefig(out, dpi=110)
    except OSError as err:
        raise ConfigError(f"--out {out!r} cannot be written: {err.strerror} ({err.filename})") from None
    except ValueError as err:  # matplotlib's unknown format, from the name's suffix
        raise ConfigError(f"--out {out!r}: {err}") from None
    finally:
        plt.close(fig)
    return out


def path_panel(ax, ee: np.ndarray, target: np.ndarray, cubes: np.ndarray, title: str, legend: bool = False) -> None:
    """One episode in 3D on ``ax`` (a 3D axis): the end-effector's path (its start marked), the
    target's (dashed) and each cube's (dotted); ``cubes`` is (steps, cubes, 3)."""
    ax.plot(*ee.T, label="end-effector")
    ax.plot(*target.T, "--", label="target")
    ax.scatter(*ee[0], marker="o", s=20)
    for c in range(cubes.shape[1]):
        ax.plot(*cubes[:, c].T, ":", color="gray", label="cubes" if c == 0 else None)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (m)", fontsize=7)
    ax.set_ylabel("y (m)", fontsize=7)
    ax.set_zlabel("z (m)", fontsize=7)
    if legend:
        ax.legend(fontsize=7)


def plot_run_paths(sources: Sequence[str], out: Optional[str] = None, episodes: int = 2, seed: int = 12345) -> str:
    """Greedy episodes of runs (or policy files) in 3D, like the paper's Figure 10: a row for each
    run and scenario (the scenario's first seed), a panel for each episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from netm_jax import evaluate, trained

    rows = []
    for source in sources:
        config, final, traj = evaluate.rollouts(source, episodes, seed=seed, keep_path=True)
        firsts = {}
        for i, group in enumerate(trained.seed_groups(config)):
            firsts.setdefault(group["scenario"], i)
        rows += [(pathlib.Path(source).name, sc, i, final, traj) for sc, i in firsts.items()]
    fig = plt.figure(figsize=(4.5 * episodes, 4.2 * len(rows)))
    for r, (name, scenario, s, final, traj) in enumerate(rows):
        for e in range(episodes):
            ax = fig.add_subplot(len(rows), episodes, r * episodes + e + 1, projection="3d")
            title = (
                f"{name}, {scenario}, seed {s}, episode {e}\naccuracy {100 * final['accuracy'][s, e]:.0f} %, "
                f"safe {100 * final['safe_rate'][s, e]:.0f} %"
            )
            path_panel(
                ax, traj["ee_pos"][s, e], traj["target_pos"][s, e], traj["obstacle_pos"][s, e], title, r == e == 0
            )
    fig.tight_layout()
    out = out or str(pathlib.Path(sources[0]) / "paths.png" if pathlib.Path(sources[0]).is_dir() else "paths.png")
    return _save(fig, out)
