"""Robustness of trained policies and the scripted expert: sensor noise, actuation delay and scene shifts.

    python -m experiments.robustness NETM-SAC=RUN_A SAC=RUN_B --out DIR [--episodes 50] [--axes AXIS[=v1,v2] ...]

Each NAME=SOURCE is a run folder or a policy file (``netm-jax export``). At every level of every axis each
policy's seeds roll greedy episodes with the same keys (``netm_jax.evaluate.rollouts``: each seed in the
scenario it was trained in), and the scripted expert rolls the same episodes beside the first policy. Every
level starts from the policy's own scene with the perturbations off (``NOMINAL``: a policy trained with
randomised perturbations is measured in the same task as one trained without), then changes it with the
axis's ``env.`` fields (``--set`` adds changes to every level). Writes
``robustness.json`` (every seed's means), ``robustness.md`` (means over seeds with a 95 % bootstrap interval)
and ``axis_NAME.png`` per axis (accuracy and safe rate against the perturbation's size).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import time

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import jax
import numpy as np

from experiments.claims import mean_interval
from netm_jax import evaluate, trained
from netm_jax.envs.config import PERTURBATIONS, EnvConfig
from netm_jax.validation import ConfigError

METRICS = ("accuracy", "safe_rate", "success")
EXPERT = "expert"


def _sensors(field_index: int):
    """Sets that put ``v`` on every sensor's position (index 0) or velocity (1) noise."""

    def sets(v, env):
        pair = lambda s: [v, 0.0] if field_index == 0 else [0.0, v]  # noqa: E731
        return [f"env.noise_{s}={json.dumps(pair(s))}" for s in ("arm", "target", "cubes")]

    return sets


def _scaled(field: str):
    """Sets that scale the policy's own range ``field`` by ``v``."""
    return lambda v, env: [f"env.{field}={json.dumps([getattr(env, field)[0] * v, getattr(env, field)[1] * v])}"]


def _cubes(v, env):
    if env.n_observed > v:
        raise ConfigError(f"--axes cube_count={v}: the policies observe {env.n_observed} cubes; use at least that")
    return [f"env.n_obstacles={int(v)}", f"env.observed_obstacles={env.n_observed}"]


# name: (what the level means, the default levels, the level's sets given the policies' trained env config)
AXES = {
    "position_noise": ("position noise std (m), every sensor", (0.0, 0.005, 0.01, 0.02, 0.04), _sensors(0)),
    "velocity_noise": ("velocity noise std (m/s), every sensor", (0.0, 0.05, 0.1, 0.2, 0.4), _sensors(1)),
    "action_delay": ("actuation delay (control steps)", (0, 1, 2, 3, 4), lambda v, env: [f"env.action_delay={int(v)}"]),
    "action_noise": (
        "execution noise std (m)",
        (0.0, 0.005, 0.01, 0.02, 0.04),
        lambda v, env: [f"env.action_noise={v}"],
    ),
    "cube_speed": ("cube speed (x trained range)", (1.0, 2.0, 4.0), _scaled("obstacle_speed")),
    "cube_count": ("cubes in the scene (the nearest observed)", (3, 4, 5), _cubes),
    "target_amplitude": ("target-path amplitude (x trained range)", (1.0, 1.5, 2.0), _scaled("target_amplitude")),
    "target_frequency": ("target-path frequency (x trained range)", (1.0, 2.0, 4.0), _scaled("target_frequency")),
}


def parse_axes(items) -> dict:
    """``AXIS`` (its default levels) or ``AXIS=v1,v2,...``, in order; none: every axis."""
    out = {}
    for item in items or list(AXES):
        name, _, levels = item.partition("=")
        if name not in AXES:
            raise ConfigError(f"--axes {name!r} is not one of {', '.join(AXES)}")
        try:
            out[name] = tuple(float(x) for x in levels.split(",")) if levels else AXES[name][1]
        except ValueError:
            raise ConfigError(f"--axes {item!r}: levels must be numbers, e.g. {name}=0,1,2") from None
    return out


def parse_sources(items) -> dict:
    sources = {}
    for item in items:
        name, sep, source = item.partition("=")
        if not sep or not name or not source:
            raise ConfigError(f"policy {item!r} must look like NAME=RUN_DIR or NAME=policy.npz")
        if name in sources or name == EXPERT:
            raise ConfigError(f"policy name {name!r} is given twice or is reserved")
        sources[name] = source
    return sources


def _per_seed(final: dict) -> dict:
    return {m: np.asarray(final[m]).mean(axis=1).tolist() for m in METRICS}


# Every level starts from the unperturbed task, whatever a policy was trained with (randomised perturbations,
# say): the perturbation fields at their defaults, then the level's and --set's changes.
NOMINAL = [f"env.{f.name}={json.dumps(f.default)}" for f in dataclasses.fields(EnvConfig) if f.name in PERTURBATIONS]


def measure(sources: dict, axes: dict, episodes: int, backend=None, seed: int = 12345, sets=()) -> dict:
    """Every policy's and the expert's per-seed means at every level of every axis."""
    first = next(iter(sources.values()))
    env = trained.config_of(trained.policy_of(first)).env
    out = {}
    for axis, levels in axes.items():
        label, _, sets_of = AXES[axis]
        results = {name: {m: [] for m in METRICS} for name in [*sources, EXPERT]}
        for v in levels:
            level_sets = [*NOMINAL, *sets, *sets_of(v, env)]
            for i, (name, source) in enumerate(sources.items()):
                rolled = evaluate.rollouts(source, episodes, backend, seed, sets=level_sets, with_expert=i == 0)
                for m, values in _per_seed(rolled[1]).items():
                    results[name][m].append(values)
                if i == 0:
                    for m, values in _per_seed(rolled[3][0]).items():
                        results[EXPERT][m].append(values)
            print(f"{axis} = {v}: " + ", ".join(f"{n} {np.mean(r['accuracy'][-1]):.1%}" for n, r in results.items()))
        out[axis] = {
            "label": label,
            "levels": list(levels),
            "sets": [sets_of(v, env) for v in levels],
            "results": results,
        }
    return out


def _cell(values) -> str:
    mean, lo, hi = mean_interval(values)
    return f"{100 * mean:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def table_lines(study: dict) -> list:
    lines = []
    for axis, a in study["axes"].items():
        lines += [f"### {axis}: {a['label']}", "", "| level | policy | accuracy % | safe rate % | success % |"]
        lines.append("|---|---|---|---|---|")
        for j, v in enumerate(a["levels"]):
            for name, r in a["results"].items():
                cells = " | ".join(_cell(r[m][j]) for m in METRICS)
                lines.append(f"| {v:g} | {name} | {cells} |")
        lines.append("")
    return lines


def plot_axis(axis: str, a: dict, out: pathlib.Path) -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, panels = plt.subplots(1, 2, figsize=(9, 3.4))
    for name, r in a["results"].items():
        for ax, m in zip(panels, ("accuracy", "safe_rate")):
            stats = np.asarray([mean_interval(x) for x in r[m]]) * 100
            ax.errorbar(
                a["levels"],
                stats[:, 0],
                yerr=[stats[:, 0] - stats[:, 1], stats[:, 2] - stats[:, 0]],
                marker="o",
                capsize=3,
                label=name,
                linestyle="--" if name == EXPERT else "-",
            )
    for ax, m in zip(panels, ("accuracy %", "safe rate %")):
        ax.set_xlabel(a["label"])
        ax.set_ylabel(m)
        ax.grid(alpha=0.3)
    panels[0].legend(fontsize=8)
    fig.suptitle(f"{axis}: mean over seeds, 95 % bootstrap interval")
    fig.tight_layout()
    path = out / f"axis_{axis}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("policies", nargs="+", metavar="NAME=SOURCE", help="a run folder or a policy file, named")
    p.add_argument("--out", required=True, help="the study's folder: robustness.json, robustness.md, axis_*.png")
    p.add_argument("--episodes", type=int, default=50, help="greedy episodes a seed and level (default: 50)")
    p.add_argument("--axes", nargs="+", metavar="AXIS[=v1,v2]", help=f"default: all of {', '.join(AXES)}")
    p.add_argument("--backend", choices=("mjx", "cpu"), help="default: each run's own")
    p.add_argument("--seed", type=int, default=12345, help="the episodes' key (default: 12345)")
    p.add_argument("--set", action="append", default=[], metavar="env.FIELD=VALUE", help="a change for every level")
    args = p.parse_args(argv)
    try:
        if args.episodes < 1:
            raise ConfigError(f"--episodes={args.episodes} must be at least 1")
        sources, axes = parse_sources(args.policies), parse_axes(args.axes)
        t0 = time.perf_counter()
        measured = measure(sources, axes, args.episodes, args.backend, args.seed, args.set)
    except ConfigError as err:
        raise SystemExit(f"error: {err}") from None
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    study = {
        "sources": sources,
        "episodes": args.episodes,
        "seed": args.seed,
        "sets": args.set,
        "device": str(jax.devices()[0].device_kind),
        "wall_s": round(time.perf_counter() - t0, 1),
        "axes": measured,
    }
    (out / "robustness.json").write_text(json.dumps(study, indent=1))
    header = [
        "# Robustness",
        "",
        f"{args.episodes} greedy episodes a seed and level, the same episodes for every policy; "
        f"{study['device']}, {study['wall_s']} s. Each cell: the mean over seeds [95 % bootstrap interval].",
        "",
    ]
    (out / "robustness.md").write_text("\n".join(header + table_lines(study)))
    for axis, a in measured.items():
        plot_axis(axis, a, out)
    print(f"wrote {out}/robustness.md, robustness.json and {len(measured)} plots in {study['wall_s']} s")


if __name__ == "__main__":
    main()
