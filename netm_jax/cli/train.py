"""``netm-jax train``: a run's config from its flags (and ``--config``, ``--set``), then the host loop."""

from __future__ import annotations

import signal
import sys

from netm_jax.cli.args import UsageError, positive_int, seed_int


def train_config(args):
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
RUN_CONTROL = (
    "command",
    "func",
    "out",
    "resume",
    "overwrite",
    "quiet",
    "episodes",
    "stop_accuracy",
    "stop_after",
    "devices",
    "resume_at",
    "wandb",
)


def cmd_train(args) -> int:
    """Exit status: 0 a finished run; 1 the run stopped on an error of its own (non-finite values, a
    pre-fill short of its target, a full disk); 2 a refused command line or config; 128 + the signal
    (130 SIGINT, 143 SIGTERM) where a signal stopped it, as shells report a process the signal killed."""
    from netm_jax import host_loop
    from netm_jax.files import DiskFullError
    from netm_jax.gail.rounds import PrefillError
    from netm_jax.run_folder import NonFiniteError

    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite exclude each other")
    if args.resume_at is not None and not args.resume:
        raise UsageError("--resume-at picks the checkpoint --resume continues from: pass --resume too")
    if args.resume:
        # A resumed run keeps its saved config; only its length may change (--episodes extends it).
        given = [
            f"--{k.replace('_', '-')}" for k, v in vars(args).items() if k not in RUN_CONTROL and v not in (None, [])
        ]
        if given:
            raise UsageError(
                f"--resume continues the run under its saved config; {', '.join(given)} cannot change it "
                "(only --episodes may, to extend the run)"
            )
    tracker = None
    if args.wandb:
        from netm_jax.tracking import wandb_factory

        tracker = wandb_factory(args.wandb)  # refused here, before the run folder, where wandb is missing
    config = None if args.resume else train_config(args)
    try:
        summary = host_loop.train(
            config,
            args.out,
            overwrite=args.overwrite,
            progress=not args.quiet,
            stop_accuracy=args.stop_accuracy,
            resume=args.resume,
            stop_after=args.stop_after,
            devices=args.devices,
            episodes=args.episodes if args.resume else None,
            resume_at=args.resume_at,
            tracker=tracker,
        )
    except NonFiniteError as err:
        print(f"netm-jax train: stopped: {err} ({args.out}/diagnostic.json)", file=sys.stderr)
        return 1
    except (PrefillError, DiskFullError) as err:
        print(f"netm-jax train: stopped: {err}", file=sys.stderr)
        return 1
    f = summary["final_100"]
    earlier = summary.get("wall_s_earlier") or 0.0  # a resumed run: the calls before this one (None: not recorded)
    took = f"{summary['wall_s']:.1f} s" + (
        f" ({earlier + summary['wall_s']:.1f} s with the earlier calls)" if earlier else ""
    )
    print(
        f"{args.out}: {summary['episodes']} episodes x {summary['seeds']} seeds in {took} on {summary['device']}; "
        f"last-100 accuracy {100 * f['accuracy']['mean']:.1f}% (std {100 * f['accuracy']['std_over_seeds']:.1f}), "
        f"safe rate {100 * f['safe_rate']['mean']:.1f}%, reward {f['reward']['mean']:.0f}"
    )
    if summary["interrupted"]:
        signum = int(getattr(signal, summary["interrupted"]))
        print(
            f"netm-jax train: {summary['interrupted']}: stopped at episode {summary['episodes']} with a checkpoint; "
            f"`netm-jax train --resume --out {args.out}` continues the run",
            file=sys.stderr,
        )
        return 128 + signum
    return 0


def add_config_flags(p) -> None:
    """The flags that set config fields (``train`` and ``config`` share them), each naming its default."""
    from netm_jax.agents.config import ALGOS
    from netm_jax.envs.config import BACKENDS, DYNAMICS, FK, OBSTACLE_OBS, SCENARIOS
    from netm_jax.replay import REPLAYS
    from netm_jax.reward_config import REWARDS
    from netm_jax.train_config import CPU_LOOPS, TrainConfig

    d = TrainConfig()  # the defaults a flag left out keeps (and --config may change)
    p.add_argument("--config", help="YAML or JSON file with any TrainConfig fields; flags override it")
    p.add_argument("--algo", choices=ALGOS, help=f"the learner (default: {d.agent.algo})")
    p.add_argument("--replay", choices=REPLAYS, help=f"the replay mechanism (default: {d.replay.name})")
    p.add_argument("--reward", choices=REWARDS, help=f"OSR or GSR (default: {d.env.reward.name})")
    p.add_argument("--scenario", choices=SCENARIOS, help=f"static or moving target (default: {d.env.scenario})")
    p.add_argument("--backend", choices=BACKENDS, help=f"mjx (any device) or cpu (MuJoCo C) (default: {d.env.backend})")
    p.add_argument(
        "--dynamics",
        choices=DYNAMICS,
        help=f"physics: servos and 10 substeps a step; kinematic: joints set from the IK (default: {d.env.dynamics})",
    )
    p.add_argument(
        "--fk",
        choices=FK,
        help="the MJX backend's IK kinematics (kernel: one GPU kernel, "
        f"the fast path on a GPU, docs/environment.md) (default: {d.env.fk})",
    )
    p.add_argument(
        "--obstacle-obs",
        choices=OBSTACLE_OBS,
        help=f"all three cubes in the observation, or the nearest (default: {d.env.obstacle_obs})",
    )
    p.add_argument(
        "--cpu-loop",
        choices=CPU_LOOPS,
        help="how the cpu backend trains (host: MuJoCo C stepped from Python; "
        f"jit: each chunk one program, MuJoCo C through a callback, docs/training.md) (default: {d.cpu_loop})",
    )
    p.add_argument("--seeds", type=positive_int, help=f"agents trained side by side (default: {d.seeds})")
    p.add_argument("--seed", type=seed_int, help=f"the first seed; the others follow it (default: {d.seed})")
    p.add_argument("--episodes", type=positive_int, help=f"episodes of training (default: {d.episodes})")
    p.add_argument(
        "--num-envs", type=positive_int, help=f"environments each agent steps at once (default: {d.num_envs})"
    )
    p.add_argument(
        "--updates-per-step", type=int, help=f"gradient updates per environment step (default: {d.updates_per_step})"
    )
    p.add_argument("--batch-size", type=positive_int, help=f"transitions an update (default: {d.batch_size})")
    p.add_argument("--warmup-steps", type=int, help=f"random steps before the first update (default: {d.warmup_steps})")
    p.add_argument(
        "--capacity",
        type=positive_int,
        help=f"replay capacity (transitions per agent) (default: {d.replay.capacity:,})",
    )
    p.add_argument(
        "--demos", help="netm: demonstrations file from `netm-jax demos` (default: roll the scripted expert at start)"
    )
    p.add_argument(
        "--chunk-episodes",
        type=positive_int,
        help=f"episodes per jitted chunk between progress lines (default: {d.chunk_episodes})",
    )
    p.add_argument(
        "--set", action="append", metavar="SECTION.FIELD=VALUE", help="any config field, e.g. env.ik_iterations=3"
    )
    p.add_argument(
        "--checkpoint-every", type=positive_int, help=f"episodes between checkpoints (default: {d.checkpoint_every})"
    )


def add_parser(sub) -> None:
    p = sub.add_parser("train", help="train agents side by side over seeds and write a run folder")
    p.add_argument("--out", required=True, help="run folder (refused if it already holds a run)")
    add_config_flags(p)
    p.add_argument(
        "--stop-accuracy",
        type=float,
        help="stop when the last-100-episode mean accuracy, a fraction in (0, 1], reaches this",
    )
    p.add_argument(
        "--stop-after", type=positive_int, help="checkpoint and stop after this many episodes (continue with --resume)"
    )
    p.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its latest checkpoint (its saved config; --episodes N extends it to N)",
    )
    p.add_argument(
        "--resume-at",
        type=positive_int,
        metavar="EPISODE",
        help="with --resume: continue from the checkpoint at this episode, not the newest intact one "
        "(the newer ones are deleted: the run writes them again)",
    )
    p.add_argument(
        "--devices",
        type=int,
        default=0,
        help="local devices the seeds are split over (default 0: all that divide --seeds evenly; on a CPU, one "
        "device per core; 1: the one-device program)",
    )
    p.add_argument(
        "--wandb",
        nargs="?",
        const="online",
        choices=("online", "offline"),
        help="also log to Weights & Biases, if installed (offline: under the run folder, no account needed)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_train)


def cmd_config(args) -> int:
    import json

    import yaml

    from netm_jax import config_io

    class Dumper(yaml.SafeDumper):  # sections as blocks, lists of numbers on one line
        pass

    Dumper.add_representer(list, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True))
    data = json.loads(json.dumps(config_io.to_dict(train_config(args))))  # tuples as lists, as YAML holds them
    text = yaml.dump(data, Dumper=Dumper, sort_keys=False, default_flow_style=False, width=120)
    if args.out:
        from netm_jax.files import write_atomic

        write_atomic(args.out, text.encode())
        print(f"wrote {args.out}; `netm-jax train --config {args.out} --out RUN` trains it")
    else:
        sys.stdout.write(text)
    return 0


def add_config_parser(sub) -> None:
    p = sub.add_parser(
        "config", help="print the whole config that train's flags make, as the YAML that --config reads back"
    )
    add_config_flags(p)
    p.add_argument("--out", help="write the YAML to this file instead of printing it")
    p.set_defaults(func=cmd_config)
