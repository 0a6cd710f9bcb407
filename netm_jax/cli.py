"""The ``netm-jax`` command line.

    netm-jax train --algo sac --replay uniform --reward osr --scenario static --seeds 3 \
                   --episodes 1000 --backend mjx --out runs/sac-static
    netm-jax eval runs/sac-static --episodes 100       # greedy policy, mean and std over seeds
    netm-jax plot runs/sac-static [runs/other ...]     # learning curves to PNG
    netm-jax expert --scenario dynamic --episodes 5    # the scripted expert's metrics
    netm-jax demos --scenario dynamic --episodes 200 --out demos/dynamic.npz   # NETM's demonstrations

Errors in flags or values print one line and exit with status 2, like argparse's own.
Compiled programs are kept in JAX's persistent compilation cache, ``~/.cache/netm-jax/jax`` by default
(``NETM_JAX_COMPILE_CACHE=DIR`` or ``off``; ``netm_jax/compile_cache.py``).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys


def _cpu_flags():
    # Before jax starts: MJX on CPU needs the first (DESIGN.md, "A trap on CPU"); one CPU device per
    # core lets a run's seeds split over the cores (--devices; netm_jax/xla_flags.py says why).
    from netm_jax.xla_flags import apply_cpu_flags

    apply_cpu_flags(host_devices=True)


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def seed_int(text: str) -> int:
    """A seed as ``TrainConfig.seed`` allows it, for every command's ``--seed``."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 2147483647], got {text!r}") from None
    if not 0 <= value <= 2**31 - 1:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 2147483647], got {value}")
    return value


def _env_flags(p: argparse.ArgumentParser, backend: bool = True):
    """The environment's flags; ``backend=False`` where the command has one backend only (demos roll in MJX)."""
    from netm_jax.envs.config import BACKENDS, DYNAMICS, OBSTACLE_OBS, SCENARIOS
    from netm_jax.rewards import REWARDS

    p.add_argument("--scenario", choices=SCENARIOS, default="static")
    p.add_argument("--reward", choices=REWARDS, default="osr")
    if backend:
        p.add_argument("--backend", choices=BACKENDS, default="cpu")
    p.add_argument("--dynamics", choices=DYNAMICS, default="physics")
    p.add_argument("--obstacle-obs", choices=OBSTACLE_OBS, default="all")


def cmd_expert(args) -> int:
    import jax
    import numpy as np

    from netm_jax import envs, expert

    env = envs.make(args.scenario, args.reward, args.backend, dynamics=args.dynamics, obstacle_obs=args.obstacle_obs)
    policy = jax.jit(expert.make_policy(env.cfg))
    key = jax.random.PRNGKey(args.seed)
    if args.backend == "mjx":
        from netm_jax.envs.rollout import rollout

        final, _ = jax.jit(lambda k: rollout(env, policy, k, args.episodes))(key)
        per_episode = {k: np.asarray(final[k]) for k in ("accuracy", "safe_rate", "episode_reward", "success")}
    else:
        rows = []
        for k in jax.random.split(key, args.episodes):
            s = env.reset(k)
            for _ in range(env.cfg.episode_length):
                s = env.step(s, np.asarray(policy(s.obs), np.float64))
            rows.append({m: float(s.metrics[m]) for m in ("accuracy", "safe_rate", "episode_reward", "success")})
        per_episode = {m: np.array([r[m] for r in rows]) for m in rows[0]}
    summary = {k: {"mean": float(v.mean()), "std": float(v.std())} for k, v in per_episode.items()}
    print(
        f"scripted expert, {args.scenario} scenario, {args.episodes} episodes ({args.backend}, {args.dynamics}): "
        f"accuracy {100 * summary['accuracy']['mean']:.1f}%  safe rate {100 * summary['safe_rate']['mean']:.1f}%  "
        f"success {100 * summary['success']['mean']:.0f}%  reward {summary['episode_reward']['mean']:.0f}"
    )
    if args.json:
        print(json.dumps(summary))
    return 0


def cmd_demos(args) -> int:
    from netm_jax import demos, envs

    overrides = {"dynamics": args.dynamics, "obstacle_obs": args.obstacle_obs}
    if args.episode_length is not None:
        overrides["episode_length"] = args.episode_length
    cfg = envs.make_config(args.scenario, args.reward, "mjx", **overrides)
    out = pathlib.Path(args.out)
    # Refused before the rollout (minutes on a CPU): a file there already, or a folder in the way.
    if out.is_dir():
        raise _usage(f"--out {args.out!r} is a folder; name the .npz file to write")
    if out.exists() and not args.overwrite:
        raise _usage(f"--out {args.out!r} exists; pass --overwrite to replace it (nothing was changed)")
    d = demos.generate(cfg, args.episodes, args.seed)
    if d.episodes == 0:
        print(f"netm-jax demos: none of the {d.episodes_tried} scripted-expert episodes succeeded; nothing written "
              "(try more --episodes)", file=sys.stderr)  # fmt: skip
        return 1
    path = demos.save(args.out, d)
    print(f"{path}: {d.episodes} successful of {d.episodes_tried} scripted-expert episodes "
          f"({d.transitions:,} transitions), {args.scenario} scenario, {args.dynamics} dynamics")  # fmt: skip
    return 0


def _train_config(args):
    from netm_jax import config_io

    data = config_io.load_file(args.config) if args.config else {}
    flags = {
        "episodes": args.episodes,
        "seeds": args.seeds,
        "seed": args.seed,
        "num_envs": args.num_envs,
        "updates_per_step": args.updates_per_step,
        "batch_size": args.batch_size,
        "warmup_steps": args.warmup_steps,
        "chunk_episodes": args.chunk_episodes,
        "checkpoint_every": args.checkpoint_every,
        "cpu_loop": args.cpu_loop,
        "agent": {"algo": args.algo},
        "replay": {"name": args.replay, "capacity": args.capacity},
        "gail": {"demos": args.demos},
        "env": {
            "scenario": args.scenario,
            "backend": args.backend,
            "dynamics": args.dynamics,
            "fk": args.fk,
            "obstacle_obs": args.obstacle_obs,
            "reward": {"name": args.reward},
        },
    }

    def prune(d):  # the flags not given, and the sections left empty by that
        kept = {k: prune(v) if isinstance(v, dict) else v for k, v in d.items() if v is not None}
        return {k: v for k, v in kept.items() if v != {}}

    data = config_io.apply_sets(config_io.merge(data, prune(flags)), args.set or [])
    return config_io.from_dict(data)


# `train` flags that steer a run rather than configure it: all that --resume accepts (--episodes
# extends the run). Every other flag sets a config field, which a resumed run's config.json decides.
RUN_CONTROL = ("command", "func", "out", "resume", "overwrite", "quiet", "episodes", "stop_accuracy", "stop_after", "devices")


def cmd_train(args) -> int:
    from netm_jax import runner

    if args.resume and args.overwrite:
        raise _usage("--resume and --overwrite exclude each other")
    if args.resume:
        # A resumed run keeps its saved config; only its length may change (--episodes extends it).
        given = [f"--{k.replace('_', '-')}" for k, v in vars(args).items() if k not in RUN_CONTROL and v not in (None, [])]
        if given:
            raise _usage(f"--resume continues the run under its saved config; {', '.join(given)} cannot change it "
                         "(only --episodes may, to extend the run)")  # fmt: skip
    config = None if args.resume else _train_config(args)
    try:
        summary = runner.train(
            config, args.out, overwrite=args.overwrite, progress=not args.quiet, stop_accuracy=args.stop_accuracy,
            resume=args.resume, stop_after=args.stop_after, devices=args.devices,
            episodes=args.episodes if args.resume else None,
        )  # fmt: skip
    except runner.NonFiniteError as err:
        print(f"netm-jax train: stopped: {err} ({args.out}/diagnostic.json)", file=sys.stderr)
        return 1
    except runner.PrefillError as err:
        print(f"netm-jax train: stopped: {err}", file=sys.stderr)
        return 1
    f = summary["final_100"]
    earlier = summary.get("wall_s_earlier") or 0.0  # a resumed run: the calls before this one (None: not recorded)
    took = f"{summary['wall_s']:.1f} s" + (f" ({earlier + summary['wall_s']:.1f} s with the earlier calls)" if earlier else "")
    print(
        f"{args.out}: {summary['episodes']} episodes x {summary['seeds']} seeds in {took} on {summary['device']}; "
        f"last-100 accuracy {100 * f['accuracy']['mean']:.1f}% (std {100 * f['accuracy']['std_over_seeds']:.1f}), "
        f"safe rate {100 * f['safe_rate']['mean']:.1f}%, reward {f['reward']['mean']:.0f}"
    )
    return 0


def cmd_eval(args) -> int:
    from netm_jax import evaluate

    result = evaluate.evaluate_run(args.run_dir, args.episodes, backend=args.backend, seed=args.seed)
    for k in ("accuracy", "safe_rate", "reward", "success"):
        r = result[k]
        scale, unit = (100, "%") if k != "reward" else (1, "")
        print(f"{k:10s} {scale * r['mean']:9.2f}{unit}  std over seeds {scale * r['std']:.2f}{unit}")
    if args.json:
        print(json.dumps(result))
    return 0


def cmd_plot(args) -> int:
    from netm_jax import plotting

    out = plotting.plot_runs(args.run_dirs, args.out, smooth=args.smooth)
    print(f"wrote {out}")
    return 0


class _UsageError(Exception):
    pass


def _usage(message: str) -> "_UsageError":
    return _UsageError(message)


class _Parser(argparse.ArgumentParser):
    """One line per error (and exit status 2), not the whole usage block."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from netm_jax.agents.config import ALGOS
    from netm_jax.envs.config import BACKENDS, DYNAMICS, FK, OBSTACLE_OBS, SCENARIOS
    from netm_jax.replay import REPLAYS
    from netm_jax.rewards import REWARDS
    from netm_jax.train_config import CPU_LOOPS

    parser = _Parser(prog="netm-jax", description="Expert-guided replay for obstacle-avoiding Panda trajectories.",
                     epilog="Compiled programs are kept in JAX's persistent compilation cache, ~/.cache/netm-jax/jax by default "
                            "(XDG_CACHE_HOME moves it; NETM_JAX_COMPILE_CACHE=DIR picks another folder, NETM_JAX_COMPILE_CACHE=off turns "
                            "it off; JAX_COMPILATION_CACHE_DIR, if set, wins).")  # fmt: skip
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("train", help="train agents side by side over seeds and write a run folder")
    p.add_argument("--out", required=True, help="run folder (refused if it already holds a run)")
    p.add_argument("--config", help="YAML or JSON file with any TrainConfig fields; flags override it")
    p.add_argument("--algo", choices=ALGOS)
    p.add_argument("--replay", choices=REPLAYS)
    p.add_argument("--reward", choices=REWARDS)
    p.add_argument("--scenario", choices=SCENARIOS)
    p.add_argument("--backend", choices=BACKENDS)
    p.add_argument("--dynamics", choices=DYNAMICS)
    p.add_argument("--fk", choices=FK, help="the MJX backend's IK kinematics (default mjx; kernel: one GPU kernel, "
                   "the fast path on a GPU, docs/environment.md)")  # fmt: skip
    p.add_argument("--obstacle-obs", choices=OBSTACLE_OBS)
    p.add_argument("--cpu-loop", choices=CPU_LOOPS, help="how the cpu backend trains (default host: MuJoCo C stepped from Python; "
                   "jit: each chunk one program, MuJoCo C through a callback, docs/training.md)")  # fmt: skip
    p.add_argument("--seeds", type=positive_int)
    p.add_argument("--seed", type=seed_int)
    p.add_argument("--episodes", type=positive_int)
    p.add_argument("--num-envs", type=positive_int)
    p.add_argument("--updates-per-step", type=int)
    p.add_argument("--batch-size", type=positive_int)
    p.add_argument("--warmup-steps", type=int)
    p.add_argument("--capacity", type=positive_int, help="replay capacity (transitions per agent)")
    p.add_argument("--demos", help="netm: demonstrations file from `netm-jax demos` (default: roll the scripted expert at start)")
    p.add_argument("--chunk-episodes", type=positive_int, help="episodes per jitted chunk between progress lines")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", help="any config field, e.g. env.ik_iterations=3")
    p.add_argument("--stop-accuracy", type=float, help="stop when the last-100-episode mean accuracy, a fraction in (0, 1], reaches this")
    p.add_argument("--stop-after", type=positive_int, help="checkpoint and stop after this many episodes (continue with --resume)")
    p.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its latest checkpoint (its saved config; --episodes N extends it to N)")
    p.add_argument("--checkpoint-every", type=positive_int, help="episodes between checkpoints (default 100)")
    p.add_argument("--devices", type=int, default=0,
                   help="local devices the seeds are split over (default 0: all that divide --seeds evenly; on a CPU, one device per core; 1: the one-device program)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("eval", help="evaluate a run's greedy policies")
    p.add_argument("run_dir")
    p.add_argument("--episodes", type=positive_int, default=100)
    p.add_argument("--backend", choices=BACKENDS, help="default: the run's own")
    p.add_argument("--seed", type=seed_int, default=12345, help="seed of the evaluation episodes")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("plot", help="learning curves (mean and band over seeds) of one or more runs")
    p.add_argument("run_dirs", nargs="+")
    p.add_argument("--out", default=None, help="PNG path (default: RUN_DIR/curves.png of the first run)")
    p.add_argument("--smooth", type=positive_int, default=10, help="moving-average window in episodes")
    p.set_defaults(func=cmd_plot)
    p = sub.add_parser("expert", help="run the scripted expert and print its metrics")
    _env_flags(p)
    p.add_argument("--episodes", type=positive_int, default=5)
    p.add_argument("--seed", type=seed_int, default=0)
    p.add_argument("--json", action="store_true", help="also print the summary as JSON")
    p.set_defaults(func=cmd_expert)

    p = sub.add_parser("demos", help="roll the scripted expert in MJX and save its successful episodes (NETM's demonstrations)")
    _env_flags(p, backend=False)  # always MJX: a --backend here would be accepted and ignored
    p.set_defaults(dynamics="physics")
    p.add_argument("--episodes", type=positive_int, default=200, help="episodes rolled (only the successful ones are kept)")
    p.add_argument("--episode-length", type=positive_int, help="steps per episode (default: the environment's, 100)")
    p.add_argument("--seed", type=seed_int, default=0)
    p.add_argument("--out", required=True, help=".npz file to write (refused if it exists)")
    p.add_argument("--overwrite", action="store_true", help="replace the file already at --out")
    p.set_defaults(func=cmd_demos)
    return parser


def main(argv: list[str] | None = None) -> int:
    _cpu_flags()
    parser = build_parser()
    args = parser.parse_args(argv)
    from netm_jax import compile_cache
    from netm_jax.validation import ConfigError

    try:
        compile_cache.enable()  # before anything compiles: a second run of the same shapes skips XLA's compile
        return args.func(args)
    except (ConfigError, _UsageError) as err:
        print(f"netm-jax {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
