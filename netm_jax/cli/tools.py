"""The commands around a run: ``eval``, ``export``, ``render``, ``plot``, ``expert`` and ``demos``."""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from netm_jax.cli.args import UsageError, positive_int, seed_int


def _env_flags(p: argparse.ArgumentParser, backend: bool = True):
    """The environment's flags; ``backend=False`` where the command has one backend only (demos roll in MJX)."""
    from netm_jax.envs.config import BACKENDS, DYNAMICS, OBSTACLE_OBS, SCENARIOS
    from netm_jax.reward_config import REWARDS

    p.add_argument("--scenario", choices=SCENARIOS, default="static", help="static or moving target (default: static)")
    p.add_argument("--reward", choices=REWARDS, default="osr", help="the reward scored (default: osr)")
    if backend:
        p.add_argument("--backend", choices=BACKENDS, default="cpu", help="mjx or cpu (MuJoCo C) (default: cpu)")
    p.add_argument("--dynamics", choices=DYNAMICS, default="physics", help="physics or kinematic (default: physics)")
    p.add_argument(
        "--obstacle-obs", choices=OBSTACLE_OBS, default="all", help="all three cubes or the nearest (default: all)"
    )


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
    from netm_jax import envs
    from netm_jax.gail import demos

    overrides = {"dynamics": args.dynamics, "obstacle_obs": args.obstacle_obs}
    if args.episode_length is not None:
        overrides["episode_length"] = args.episode_length
    cfg = envs.make_config(args.scenario, args.reward, "mjx", **overrides)
    out = pathlib.Path(args.out)
    # Refused before the rollout (minutes on a CPU): a file there already, or a folder in the way.
    if out.is_dir():
        raise UsageError(f"--out {args.out!r} is a folder; name the .npz file to write")
    if out.exists() and not args.overwrite:
        raise UsageError(f"--out {args.out!r} exists; pass --overwrite to replace it (nothing was changed)")
    d = demos.generate(cfg, args.episodes, args.seed)
    if d.episodes == 0:
        print(
            f"netm-jax demos: none of the {d.episodes_tried} scripted-expert episodes succeeded; nothing written "
            "(try more --episodes)",
            file=sys.stderr,
        )
        return 1
    path = demos.save(args.out, d)
    print(
        f"{path}: {d.episodes} successful of {d.episodes_tried} scripted-expert episodes "
        f"({d.transitions:,} transitions), {args.scenario} scenario, {args.dynamics} dynamics"
    )
    return 0


def _eval_table(result: dict) -> list:
    """The per-seed table of ``netm-jax eval``: the actors' greedy figures beside the expert's."""
    cols = ("accuracy", "safe_rate", "success")
    head = "  ".join(f"{c.replace('_', ' '):>10s}" for c in cols)
    lines = [f"{'seed':>4s}  {'scenario':8s}  {head}   | expert {head}"]

    def cells(r, i):
        return "  ".join(f"{100 * r[c]['per_seed'][i]:9.1f}%" for c in cols)

    for i, scenario in enumerate(result["scenarios"]):
        lines.append(f"{i:4d}  {scenario:8s}  {cells(result, i)}   |        {cells(result['expert'], i)}")

    def mean(r):
        return "  ".join(f"{100 * r[c]['mean']:9.1f}%" for c in cols)

    def std(r):
        return "  ".join(f"{'±' + format(100 * r[c]['std'], '.1f'):>9s}%" for c in cols)

    lines.append(f"{'mean':>4s}  {'':8s}  {mean(result)}   |        {mean(result['expert'])}")
    lines.append(f"{'std':>4s}  {'':8s}  {std(result)}   |        {std(result['expert'])}")
    return lines


def cmd_eval(args) -> int:
    from netm_jax import evaluate

    result = evaluate.evaluate(args.source, args.episodes, backend=args.backend, seed=args.seed, sets=args.set)
    scene = ", ".join(args.set) if args.set else "as trained"
    print(f"{args.source}: {args.episodes} greedy episodes a seed, scene {scene}; the scripted expert in the same ones")
    print("\n".join(_eval_table(result)))
    if args.json:
        print(json.dumps(result))
    return 0


def cmd_export(args) -> int:
    from netm_jax import policy, trained

    out = pathlib.Path(args.out)
    if out.is_dir():
        raise UsageError(f"--out {args.out!r} is a folder; name the .npz file to write")
    if out.with_suffix(".npz").exists() and not args.overwrite:
        raise UsageError(f"--out {args.out!r} exists; pass --overwrite to replace it (nothing was changed)")
    path = trained.export(args.run_dir, args.out, args.seeds_per_group)
    p = policy.load(path)
    print(
        f"{path}: {p.algo} greedy actors of {p.seeds} seeds, obs {p.observation_size} -> action {p.action_size} "
        f"({path.stat().st_size / 1024:.0f} KiB); netm_jax.policy.load reads it with NumPy alone"
    )
    return 0


def cmd_render(args) -> int:
    import netm_jax.gl_backend  # noqa: F401, I001 (MUJOCO_GL chosen before MuJoCo is imported)
    from netm_jax import render

    path, finals = render.render(
        args.source,
        args.out,
        args.episodes,
        args.seed,
        args.agent_seed,
        sets=args.set,
        width=args.width,
        height=args.height,
    )
    rows = "; ".join(
        f"episode {i + 1}: accuracy {100 * f['accuracy']:.0f} %, safe {100 * f['safe_rate']:.0f} %"
        for i, f in enumerate(finals)
    )
    note = "" if path.suffix == pathlib.Path(args.out).suffix else " (no video encoder: pip install 'netm-jax[video]')"
    print(f"wrote {path}{note}: seed {args.agent_seed}'s greedy policy; {rows}")
    return 0


def cmd_plot(args) -> int:
    from netm_jax import plotting

    if args.paths:
        out = plotting.plot_run_paths(args.run_dirs, args.out, episodes=args.episodes, seed=args.seed)
    else:
        out = plotting.plot_runs(args.run_dirs, args.out, smooth=args.smooth)
    print(f"wrote {out}")
    return 0


def add_parsers(sub) -> None:
    """The commands around a run: eval, export, render, plot, expert, demos."""
    from netm_jax.envs.config import BACKENDS

    p = sub.add_parser(
        "eval", help="greedy episodes of a run's or a policy file's actors, the scripted expert beside them"
    )
    p.add_argument("source", help="a finished run folder (netm-jax train --out) or a policy file (netm-jax export)")
    p.add_argument("--episodes", type=positive_int, default=100, help="greedy episodes per seed (default: 100)")
    p.add_argument("--backend", choices=BACKENDS, help="default: the run's own")
    p.add_argument("--seed", type=seed_int, default=12345, help="seed of the evaluation episodes (default: 12345)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="env.FIELD=VALUE",
        help="change the scene, e.g. env.obstacle_speed=[0.1,0.2] or env.scenario=dynamic (repeatable)",
    )
    p.add_argument("--json", action="store_true", help="also print the result as JSON")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("export", help="write a run's greedy actors as a NumPy policy file (netm_jax.policy.load)")
    p.add_argument("run_dir", help="a finished run folder (netm-jax train --out)")
    p.add_argument("--out", required=True, help=".npz file to write (refused if it exists)")
    p.add_argument(
        "--seeds-per-group",
        type=positive_int,
        help="keep the first N seeds of each scenario (of each group of a sweep) (default: every seed)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace the file already at --out")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("render", help="a video of greedy episodes: arm, cubes, target, the end-effector's trail")
    p.add_argument("source", help="a finished run folder or a policy file")
    p.add_argument("--out", default="episodes.mp4", help="video to write, .mp4 or .gif (default: episodes.mp4)")
    p.add_argument("--episodes", type=positive_int, default=1, help="episodes, one after the other (default: 1)")
    p.add_argument("--agent-seed", type=int, default=0, help="which of the run's seeds acts (default: 0)")
    p.add_argument("--seed", type=seed_int, default=12345, help="seed of the episodes (default: 12345)")
    p.add_argument("--width", type=positive_int, default=480, help="frame width in pixels (default: 480)")
    p.add_argument("--height", type=positive_int, default=360, help="frame height in pixels (default: 360)")
    p.add_argument(
        "--set", action="append", default=[], metavar="env.FIELD=VALUE", help="change the scene, as eval's --set"
    )
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("plot", help="learning curves (mean and band over seeds) of one or more runs, or their paths")
    p.add_argument("run_dirs", nargs="+", help="run folders, one curve each (with --paths: policy files too)")
    p.add_argument("--out", default=None, help="PNG path (default: RUN_DIR/curves.png, or paths.png, of the first)")
    p.add_argument("--smooth", type=positive_int, default=10, help="moving-average window in episodes (default: 10)")
    p.add_argument(
        "--paths",
        action="store_true",
        help="the greedy policy's end-effector, target and cube paths in 3D, one panel an episode (Figure 10)",
    )
    p.add_argument("--episodes", type=positive_int, default=2, help="with --paths: episodes drawn a run (default: 2)")
    p.add_argument("--seed", type=seed_int, default=12345, help="with --paths: seed of the episodes (default: 12345)")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("expert", help="run the scripted expert and print its metrics")
    _env_flags(p)
    p.add_argument("--episodes", type=positive_int, default=5, help="episodes rolled (default: 5)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the episodes (default: 0)")
    p.add_argument("--json", action="store_true", help="also print the summary as JSON")
    p.set_defaults(func=cmd_expert)

    p = sub.add_parser(
        "demos", help="roll the scripted expert in MJX and save its successful episodes (NETM's demonstrations)"
    )
    _env_flags(p, backend=False)  # always MJX: a --backend here would be accepted and ignored
    p.set_defaults(dynamics="physics")
    p.add_argument(
        "--episodes",
        type=positive_int,
        default=200,
        help="episodes rolled (only the successful ones are kept) (default: 200)",
    )
    p.add_argument("--episode-length", type=positive_int, help="steps per episode (default: the environment's, 100)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the episodes (default: 0)")
    p.add_argument("--out", required=True, help=".npz file to write (refused if it exists)")
    p.add_argument("--overwrite", action="store_true", help="replace the file already at --out")
    p.set_defaults(func=cmd_demos)
