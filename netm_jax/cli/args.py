"""What every ``netm-jax`` command shares: one-line errors and the argument types."""

from __future__ import annotations

import argparse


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


class UsageError(Exception):
    """A refusal of the command line itself (flags that exclude each other), printed as one line with exit status 2."""


class Parser(argparse.ArgumentParser):
    """One line per error (and exit status 2), not the whole usage block."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")
