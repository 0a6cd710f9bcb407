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
import sys

from netm_jax.cli import tools, train
from netm_jax.cli.args import Parser, UsageError, positive_int, seed_int

train_config = train.train_config  # the config a `netm-jax train` command line makes (tests, experiments)


def _cpu_flags():
    # Before jax starts: MJX on CPU needs the first (netm_jax/xla_flags.py); one CPU device per
    # core lets a run's seeds split over the cores (--devices; netm_jax/xla_flags.py says why).
    from netm_jax.xla_flags import apply_cpu_flags

    apply_cpu_flags(host_devices=True)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="netm-jax",
        description="Expert-guided replay for obstacle-avoiding Panda trajectories.",
        epilog="Compiled programs are kept in JAX's persistent compilation cache, ~/.cache/netm-jax/jax by default "
        "(XDG_CACHE_HOME moves it; NETM_JAX_COMPILE_CACHE=DIR picks another folder, NETM_JAX_COMPILE_CACHE=off turns "
        "it off; JAX_COMPILATION_CACHE_DIR, if set, wins).",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    train.add_parser(sub)
    tools.add_parsers(sub)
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
    except (ConfigError, UsageError) as err:
        print(f"netm-jax {args.command}: error: {err}", file=sys.stderr)
        return 2


__all__ = ["main", "build_parser", "positive_int", "seed_int", "train_config"]
