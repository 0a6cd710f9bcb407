"""The ``netm-jax`` command line.

    netm-jax train --algo sac --replay uniform --reward osr --scenario static --seeds 3 \
                   --episodes 1000 --backend mjx --out runs/sac-static
    netm-jax eval runs/sac-static --episodes 100       # greedy policies per seed, the expert beside them
    netm-jax eval runs/sac-static --set env.obstacle_speed=[0.1,0.2]   # ... in a changed scene
    netm-jax export runs/sac-static --out sac.npz      # the actors as a NumPy policy file
    netm-jax plot runs/sac-static [runs/other ...]     # learning curves to PNG
    netm-jax plot runs/sac-static --paths              # greedy episodes in 3D (Figure 10)
    netm-jax config --algo ddpg --replay netm          # the whole config as YAML, for --config
    netm-jax expert --scenario dynamic --episodes 5    # the scripted expert's metrics
    netm-jax demos --scenario dynamic --episodes 200 --out demos/dynamic.npz   # NETM's demonstrations

Errors in flags or values print one line and exit with status 2, like argparse's own.
Compiled programs are kept in JAX's persistent compilation cache, ``~/.cache/netm-jax/jax`` by default
(``NETM_JAX_COMPILE_CACHE=DIR`` or ``off``; ``netm_jax/compile_cache.py``).
"""

from __future__ import annotations

import argparse
import pathlib
import signal
import sys

from netm_jax.cli import tools, train
from netm_jax.cli.args import Parser, UsageError, positive_int, seed_int

train_config = train.train_config  # the config a `netm-jax train` command line makes (tests, experiments)


def _cpu_flags():
    # Before jax starts: MJX on CPU needs the first (netm_jax/xla_flags.py); one CPU device per
    # core lets a run's seeds split over the cores (--devices; netm_jax/xla_flags.py says why).
    from netm_jax.xla_flags import apply_cpu_flags

    apply_cpu_flags(host_devices=True)


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("netm-jax")
    except metadata.PackageNotFoundError:  # a source tree on sys.path, not installed
        return "(not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="netm-jax",
        description="Expert-guided replay for obstacle-avoiding Panda trajectories.",
        epilog="Compiled programs are kept in JAX's persistent compilation cache, ~/.cache/netm-jax/jax by default "
        "(XDG_CACHE_HOME moves it; NETM_JAX_COMPILE_CACHE=DIR picks another folder, NETM_JAX_COMPILE_CACHE=off turns "
        "it off; JAX_COMPILATION_CACHE_DIR, if set, wins).",
    )
    parser.add_argument("--version", action="version", version=f"netm-jax {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    train.add_parser(sub)
    train.add_config_parser(sub)
    tools.add_parsers(sub)
    return parser


class _Terminated(KeyboardInterrupt):
    """SIGTERM outside a training loop (which stops at its next chunk boundary instead), raised like Ctrl-C's
    KeyboardInterrupt so that the command's clean-up runs."""

    signum = signal.SIGTERM

    def __str__(self):
        return "terminated (SIGTERM)"


def _terminate(signum, frame):
    raise _Terminated()


def _interrupt_in(err: BaseException):
    """The KeyboardInterrupt ``err`` is or was raised from (an extension module's import turns one into an
    ImportError), or None."""
    while err is not None:
        if isinstance(err, KeyboardInterrupt):
            return err
        err = err.__cause__ or err.__context__
    return None


def main(argv: list[str] | None = None) -> int:
    """The command's exit status: 0 done, 1 a run stopped on an error of its own, 2 a refused command line,
    128 + the signal where SIGINT (130) or SIGTERM (143) stopped it, at any moment, its imports included."""
    previous = signal.signal(signal.SIGTERM, _terminate)
    args = None
    try:
        _cpu_flags()
        args = build_parser().parse_args(argv)
        return _run(args)
    except BaseException as err:
        interrupt = _interrupt_in(err)
        if interrupt is None:
            raise
        command = getattr(args, "command", None)
        prefix = f"netm-jax {command}" if command else "netm-jax"
        print(f"{prefix}: {str(interrupt) or 'interrupted (SIGINT)'}{_how_to_go_on(args)}", file=sys.stderr)
        return 128 + int(getattr(interrupt, "signum", signal.SIGINT))
    finally:
        signal.signal(signal.SIGTERM, previous)


def _how_to_go_on(args) -> str:
    """After an interrupt: the command that continues what it stopped."""
    if args is None:  # before the command line was read
        return "; nothing had begun: the same command starts it"
    if args.command != "train":
        return ""
    if (pathlib.Path(args.out) / "config.json").is_file():
        return f"; `netm-jax train --resume --out {args.out}` continues the run"
    return "; the run had not begun: the same command starts it"


def _run(args) -> int:
    from netm_jax import compile_cache
    from netm_jax.validation import ConfigError

    try:
        compile_cache.enable()  # before anything compiles: a second run of the same shapes skips XLA's compile
        return args.func(args)
    except (ConfigError, UsageError) as err:
        print(f"netm-jax {args.command}: error: {err}", file=sys.stderr)
        return 2


__all__ = ["main", "build_parser", "positive_int", "seed_int", "train_config"]
