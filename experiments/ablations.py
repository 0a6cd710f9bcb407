"""The ablations the paper does not run, one study per notebook under ``notebooks/``.

    python -m experiments.ablations gsr_terms --preset paper --out experiments/results/ablations   # GPU
    python -m experiments.ablations all --preset smoke --out /tmp/ablations                         # CPU, minutes

Studies (scenario 2, the dynamic one, where the paper says GSR and NETM matter most):

- ``gsr_terms``: GSR whole, and without each of its terms in turn: the velocity match (c3 = 0),
  the global repulsion (c2 = 0), the progress bonus R1 (tau = 0), the arrival bonus R2
  (delta = 0). SAC with uniform replay, so that the reward is the only thing that changes.
- ``gsr_sensitivity``: GSR's repulsion exponent n and velocity weight c3 around the defaults
  (n = 35, c3 = 10), one at a time (same learner).
  Both GSR studies' nine variants are the groups of one run (``TrainConfig.reward_sweep``: each
  group of seeds with its own constants, one program), shared by the two tables.
- ``local_repulsion`` (ours, beyond the paper): GSR with OSR's steep local repulsion added
  (``reward.c2_local``), or in place of the global one, and OSR with GSR's arrival bonus R2; OSR
  itself for scale, written as the same GSR with its other terms off, so all six variants are
  the groups of one run; a second run varies OSR + R2's bonus delta and range phi. The
  question: can one reward have GSR's accuracy and OSR's safety?
- ``netm_refresh``: NETM-SAC (OSR) with GAIL rounds during training (every 10 episodes, the
  default) against GAIL only for the pre-fill (``gail.every = 0``).
- ``pool_ratios``: NETM-SAC (OSR) with the learned pool weights, with fixed equal weights
  (1/3 each), and with weights fixed from the start at the mean the learned network settled on
  (its last 100 episodes, seeds pooled): does learning the proportions matter, or only where
  they end up?

All runs share one folder and one results file (``ablations.json``): a run two studies need is
trained once, and a cut study continues where it stopped (experiments/harness.py). Each study
writes ``<study>.md`` (its table) and ``<study>.png`` (its learning curves).
"""

from __future__ import annotations

import argparse
import json
import pathlib

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import numpy as np

from experiments import harness, study_results
from netm_jax import plotting
from netm_jax.logger import has_metrics, read_metrics
from netm_jax.rewards import RewardConfig
from netm_jax.validation import ConfigError

RESULTS = "ablations.json"
GSR_DROPS = {
    "velocity": {"c3": 0.0},
    "global repulsion": {"c2": 0.0},
    "R1 (progress)": {"tau": 0.0},
    "R2 (arrival)": {"delta": 0.0},
}
N_VALUES = (15.0, 55.0)  # around the default 35
C3_VALUES = (3.0, 30.0)  # around the default 10
STUDIES = ("gsr_terms", "gsr_sensitivity", "local_repulsion", "netm_refresh", "pool_ratios")
# local_repulsion's variants as GSR constants; OSR is GSR with c2 = c3 = tau = delta = 0 and c2_local = OSR's c2 (15).
OSR_AS_GSR = {"c2": 0.0, "c3": 0.0, "tau": 0.0, "delta": 0.0, "c2_local": 15.0}
OSR_R2 = {**OSR_AS_GSR, "delta": 4.0}  # OSR plus GSR's arrival bonus at the paper's delta
LOCAL_VARIANTS = (
    ("GSR (paper)", {}),
    ("GSR + local repulsion, c2_local = 15", {"c2_local": 15.0}),
    ("GSR + local repulsion, c2_local = 45", {"c2_local": 45.0}),
    ("GSR, local repulsion instead of global (c2 = 0, c2_local = 15)", {"c2": 0.0, "c2_local": 15.0}),
    ("OSR + arrival bonus R2", OSR_R2),
    ("OSR (as GSR: c2 = c3 = tau = delta = 0, c2_local = 15)", OSR_AS_GSR),
)
# The second run: OSR + R2 with a larger arrival bonus and a shorter repulsion range (phi), the
# settings that solve the num_envs regime (benchmarks/results/time_to_solve/).
R2_VARIANTS = (
    ("OSR + R2 (delta = 4, phi = 0.1)", OSR_R2),
    ("OSR + R2, delta = 8", {**OSR_R2, "delta": 8.0}),
    ("OSR + R2, phi = 0.05", {**OSR_R2, "phi": 0.05}),
    ("OSR + R2, delta = 8, phi = 0.05", {**OSR_R2, "delta": 8.0, "phi": 0.05}),
    ("OSR + R2, delta = 16, phi = 0.05", {**OSR_R2, "delta": 16.0, "phi": 0.05}),
    ("OSR, phi = 0.05 (no R2)", {**OSR_AS_GSR, "phi": 0.05}),
)


GSR_STUDIES = ("gsr_terms", "gsr_sensitivity")


def gsr_variants():
    """[(studies, label, changes to GSR's constants)] of both GSR studies, the default (in both)
    first: the groups of the one swept run they share, in group order."""
    named = [(GSR_STUDIES, "GSR (all terms)", {})]
    named += [(("gsr_terms",), f"GSR without {term}", ch) for term, ch in GSR_DROPS.items()]
    named += [(("gsr_sensitivity",), f"n = {n:g}", {"n": n}) for n in N_VALUES]
    return named + [(("gsr_sensitivity",), f"c3 = {c3:g}", {"c3": c3}) for c3 in C3_VALUES]


def gsr_run(preset: harness.Preset):
    """SAC, uniform replay, dynamic scenario, GSR: every variant of :func:`gsr_variants` a group of
    ``preset.seeds`` seeds of one run (``TrainConfig.reward_sweep``): one program, not nine."""
    variants = [ch for _, _, ch in gsr_variants()]
    cfg = preset.config("dynamic", "gsr", "sac", "uniform", seeds=preset.seeds * len(variants))
    return "sac-uniform-gsr-sweep-dynamic", ["gsr", "sweep"], cfg.replace(reward_sweep=tuple(variants))


def local_runs(preset: harness.Preset):
    """SAC, uniform replay, dynamic scenario: :data:`LOCAL_VARIANTS` and :data:`R2_VARIANTS`, each
    the groups of one swept run."""
    runs = []
    for name, key, named in (
        ("sac-uniform-gsr-local-sweep-dynamic", "local", LOCAL_VARIANTS),
        ("sac-uniform-osr-r2-sweep-dynamic", "r2", R2_VARIANTS),
    ):
        variants = [ch for _, ch in named]
        cfg = preset.config("dynamic", "gsr", "sac", "uniform", seeds=preset.seeds * len(variants))
        runs.append(((name, ["gsr", key, "sweep"], cfg.replace(reward_sweep=tuple(variants))), named))
    return runs


def netm_run(preset: harness.Preset, tag: str, replay_changes=None, gail_changes=None):
    cfg = preset.config("dynamic", "osr", "sac", "netm", replay_changes=replay_changes, gail_changes=gail_changes)
    return f"netm-sac-osr-dynamic-{tag}", ["netm", tag], cfg


def learned_mean_weights(run_dir: pathlib.Path) -> tuple:
    """The learned pool weights' mean over the run's last 100 episodes and its seeds."""
    m = read_metrics(run_dir)
    return tuple(round(float(np.nanmean(m[f"alpha_{p}"][:, -100:])), 4) for p in ("expert", "success", "failure"))


def study_configs(study: str, preset: harness.Preset, learned_weights=None):
    """[(label, (run name, key, TrainConfig), group)] of a study, in table order; ``group``: the
    row's group of a swept run (its index in the run's groups), None for a whole run.
    ``pool_ratios``' last variant needs the learned run's mean weights (``learned_weights``) and
    is left out without them."""
    if study in GSR_STUDIES:
        run, d = gsr_run(preset), RewardConfig()
        rows = [(label, run, g) for g, (studies, label, _) in enumerate(gsr_variants()) if study in studies]
        if study == "gsr_sensitivity":  # the default row, named by the two knobs this study turns
            rows[0] = (f"n = {d.n:g}, c3 = {d.c3:g} (default)", run, 0)
        return rows
    if study == "local_repulsion":
        return [(label, run, g) for run, named in local_runs(preset) for g, (label, _) in enumerate(named)]
    if study == "netm_refresh":
        return [
            ("NETM, GAIL every 10 episodes (default)", netm_run(preset, "learned"), None),
            ("NETM, GAIL only before training", netm_run(preset, "no-refresh", gail_changes={"every": 0}), None),
        ]
    if study == "pool_ratios":
        named = [
            ("learned weights (default)", netm_run(preset, "learned"), None),
            ("fixed 1/3 each", netm_run(preset, "fixed-equal", {"pool_weights": (1.0, 1.0, 1.0)}), None),
        ]
        if learned_weights is not None:
            named.append(
                (
                    f"fixed at the learned mean {learned_weights}",
                    netm_run(preset, "fixed-learned", {"pool_weights": learned_weights}),
                    None,
                )
            )
        return named
    raise ValueError(f"unknown study {study!r}; allowed: {', '.join(STUDIES)}")


def study_runs(
    study: str, preset: harness.Preset, out: pathlib.Path, progress: bool = True, only=None, lockstep: bool = False
):
    """Train the study's runs (``lockstep``: those still to do in one program, sharing one env
    step; see experiments.harness.run_all); returns [(label, run name, group)] in table order."""
    learned = None
    if study == "pool_ratios":  # the fixed-at-learned variant needs the learned run first
        first = study_configs(study, preset)[0][1]
        harness.run_all([first], out, RESULTS, progress, only, lockstep=lockstep)
        if has_metrics(out / first[0]):
            learned = learned_mean_weights(out / first[0])
    named = study_configs(study, preset, learned)
    unique = list({r[0]: r for _, r, _ in named}.values())  # a swept run is trained once for all its rows
    harness.run_all(unique, out, RESULTS, progress, only, lockstep=lockstep)
    return [(label, r[0], g) for label, r, g in named]


def _seeds(r: dict, group):
    """(first, end) of a row's seeds in its run: the group's, or all of them."""
    return tuple(r["summary"]["groups"][group]["seeds"]) if group is not None else (0, r["summary"]["seeds"])


def table(rows, results: dict, out: pathlib.Path) -> str:
    """``rows``: [(label, run name, group)] (see :func:`study_configs`)."""
    lines = [
        "| variant | accuracy (last 100) | safe rate | success | reward | episodes with a collision |",
        "|---|---|---|---|---|---|",
    ]
    for label, name, group in rows:
        r = results["runs"].get(name)
        if r is None:
            lines.append(f"| {label} | not run | | | | |")
            continue
        f = r["summary"]["final_100"] if group is None else r["summary"]["groups"][group]["final_100"]
        cells = []
        for k, scale, fmt in (
            ("accuracy", 100, ".2f"),
            ("safe_rate", 100, ".2f"),
            ("success", 100, ".1f"),
            ("reward", 1, ".0f"),
        ):
            mean, std = f[k]["mean"], f[k]["std_over_seeds"]
            cells.append(f"{scale * mean:{fmt}} ± {scale * std:{fmt}}{' %' if scale == 100 else ''}")
        lo, hi = _seeds(r, group)
        safe = read_metrics(out / name)["safe_rate"][lo:hi]
        cells.append(f"{(safe < 1).sum(axis=1).mean():.1f} of {safe.shape[1]}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def run_study(
    study: str,
    preset_name: str = "smoke",
    out="experiments/results/ablations",
    progress: bool = True,
    only=None,
    lockstep: bool = False,
) -> dict:
    """Train (or continue) one study and write its table and curves; returns what it wrote."""
    preset, out = harness.PRESETS[preset_name], pathlib.Path(out)
    rows = study_runs(study, preset, out, progress, only, lockstep)
    results = json.loads((out / RESULTS).read_text())
    names = {n for _, n, _ in rows}
    made = {"runs": {n: results["runs"][n] for n in sorted(names) if n in results["runs"]}}  # this study's runs
    md = "\n".join(
        [
            f"# Ablation `{study}`, preset `{preset_name}`",
            "",
            f"Made by `python -m experiments.ablations {study} --preset {preset_name}` (or notebooks/{study}.ipynb); "
            "final-100-episode means ± std over seeds; collision episodes are counted over training, mean over seeds.",
            "",
            table(rows, results, out),
            "",
            study_results.wall_clock_line(made),
        ]
        + study_results.runs_section(made)
        + study_results.failure_section(results, names)
    )
    (out / f"{study}.md").write_text(md + "\n")
    done = [(label, n, g) for label, n, g in rows if has_metrics(out / n) and n in results["runs"]]
    png = out / f"{study}.png"
    plotting.plot_runs(
        [str(out / n) for _, n, _ in done],
        str(png),
        smooth=max(1, min(20, preset.episodes // 5)),
        labels=[lab for lab, _, _ in done],
        seed_ranges=[_seeds(results["runs"][n], g) for _, n, g in done],
    )
    return {
        "markdown": md,
        "png": str(png),
        "runs": {lab: n if g is None else f"{n} (group {g})" for lab, n, g in rows},
    }


def show(result: dict) -> None:
    """Print a study's table, and in a notebook display its curves."""
    print(result["markdown"])
    try:
        from IPython import get_ipython
        from IPython.display import Image, display

        if get_ipython() is not None:
            display(Image(filename=result["png"]))
    except ImportError:  # run outside Jupyter (CI executes the notebooks' code as a script)
        pass


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("study", choices=STUDIES + ("all",))
    p.add_argument("--preset", choices=sorted(harness.PRESETS), default="smoke")
    p.add_argument("--out", default="experiments/results/ablations")
    p.add_argument("--only", nargs="*", help="train only the runs whose name contains one of these")
    p.add_argument("--quiet", action="store_true")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="a study's runs still to do in one program, sharing one environment step (netm_jax.lockstep; MJX only): "
        "netm_refresh's two NETM runs, pool_ratios' two fixed-weight runs",
    )
    args = p.parse_args(argv)
    if args.lockstep and harness.PRESETS[args.preset].backend != "mjx":
        p.error(
            f"--lockstep runs the MJX backend; preset {args.preset!r} uses {harness.PRESETS[args.preset].backend!r} "
            "(use --preset paper)"
        )
    studies = STUDIES if args.study == "all" else (args.study,)
    # The names the studies' runs will have (pool_ratios' fixed-at-learned run named before its weights are known).
    preset, placeholder = harness.PRESETS[args.preset], (1.0, 1.0, 1.0)
    names = list(
        dict.fromkeys(
            r[0]
            for st in studies
            for _, r, _ in study_configs(st, preset, placeholder if st == "pool_ratios" else None)
        )
    )
    try:
        harness.check_only(names, args.only)
    except ConfigError as err:
        p.error(str(err))
    for study in studies:
        show(run_study(study, args.preset, args.out, not args.quiet, args.only, args.lockstep))
    study_results.exit_if_failed(json.loads((pathlib.Path(args.out) / RESULTS).read_text()))


if __name__ == "__main__":
    main()
