"""A study's results file, ``<study>.json`` beside its runs: what each run made (config, summary, card,
wall-clock), read and written under a lock so that several processes can run one study's runs into one
folder; merging runs made elsewhere; and the lines every study's table ends with (the runs' wall-clock and
cards, the failures)."""

from __future__ import annotations

import contextlib
import fcntl
import json
import pathlib
import shutil
from typing import Tuple

from netm_jax import logger

_NOT_MERGED = ("checkpoints", "tensorboard", "events.out*", "*.msgpack", ".*.lock", ".*.tmp")


@contextlib.contextmanager
def _lock(path: pathlib.Path):
    """An exclusive lock on the results file ``path``: several processes (each running some of a grid's runs
    with ``--only``) may run disjoint names of one study into one folder."""
    with open(path.with_name(f".{path.name}.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _read(path: pathlib.Path) -> dict:
    return json.loads(path.read_text()) if path.is_file() else {"runs": {}}


@contextlib.contextmanager
def locked_results(path: pathlib.Path):
    """The results file, read under the lock and written back when the block ends, so that no
    process drops the entries another one recorded meanwhile."""
    with _lock(path):
        results = _read(path)
        yield results
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(json.dumps(results, indent=2))
        tmp.replace(path)  # a reader never sees half a file


def read_results(out: pathlib.Path, results_name: str) -> dict:
    """The study's results file as it is now (every process's runs); {"runs": {}} when none yet."""
    with _lock(out / results_name):
        return _read(out / results_name)


def merge(src: pathlib.Path, dst: pathlib.Path, results_name: str) -> list:
    """Bring the complete runs of the study in ``src`` (another process's, machine's or job's
    ``--out``) into ``dst``: each run's folder without its checkpoints (its metrics gzipped), and its entry
    in the results file, under ``dst``'s lock. Runs ``dst`` already holds are kept as they are. Returns the names
    merged. A run ``src`` holds no folder for is refused, before anything is written.

    When any run is new, what ``src``'s study derived from its runs comes too, as the newer: its
    results file's other entries (Figures 8-10's counts and chosen episodes) and its top-level
    ``.npz`` files (their saved paths), which need the runs' agents to make again, and agents are
    not merged."""
    src_results = read_results(src, results_name)
    theirs = src_results["runs"]
    with locked_results(dst / results_name) as results:
        new = [n for n in theirs if n not in results["runs"]]
        missing = [n for n in new if not (src / n).is_dir()]
        if missing:
            raise FileNotFoundError(f"{src}: {results_name} lists runs with no folder: {', '.join(missing)}")
        for name in new:
            shutil.copytree(src / name, dst / name, dirs_exist_ok=True, ignore=shutil.ignore_patterns(*_NOT_MERGED))
            logger.archive_metrics(dst / name)  # committed runs keep their metrics gzipped: 8x smaller
            results["runs"][name] = theirs[name]
            results.get("failed", {}).pop(name, None)
        if new:
            results.update({k: v for k, v in src_results.items() if k not in ("runs", "failed")})
            for f in src.glob("*.npz"):
                shutil.copy2(f, dst / f.name)
    return new


def failures(results: dict) -> dict:
    """The runs whose last try raised: name -> {"error", "card", "wall_s"}."""
    return results.get("failed", {})


def failure_lines(results: dict, names=None) -> list:
    """Markdown lines naming each failed run (of ``names``, when given) and its error (none: no lines)."""
    return [
        f"- `{name}` failed on {f['card']}: {f['error']}"
        for name, f in failures(results).items()
        if names is None or name in names
    ]


def failure_section(results: dict, names=None) -> list:
    """:func:`failure_lines` after a blank line, for the end of a report; [] when none failed."""
    lines = failure_lines(results, names)
    return [""] + lines if lines else []


def exit_if_failed(results: dict) -> None:
    """End the script with a non-zero status naming the failed runs, if any (the study's outputs are written first)."""
    if failures(results):
        raise SystemExit(f"failed runs (tried again by the next call): {', '.join(failures(results))}")


def final(entry: dict, metric: str) -> Tuple[float, float]:
    """(mean, std over seeds) of a run's final-100-episode metric."""
    f = entry["summary"]["final_100"][metric]
    return f["mean"], f["std_over_seeds"]


def wall_clock_line(results: dict) -> str:
    groups = {}  # runs trained in one program share one wall-clock: count it once
    for name, r in results["runs"].items():
        groups.setdefault(tuple(r.get("shared_with", [name])), r["wall_s"])
    cards = sorted({r["card"] for r in results["runs"].values()})
    return (
        f"{len(results['runs'])} runs, {sum(groups.values()):.0f} s of wall-clock in all (compile included), "
        f"on {', '.join(cards) or 'nothing yet'}."
    )


def runs_section(results: dict) -> list:
    """Markdown lines: each run's agents, wall-clock and card. Runs of one grid may come from
    different jobs and devices (a grid run across several); this is where a reader sees which."""
    if not results["runs"]:
        return []
    lines = ["", "| run | agents | wall-clock | card |", "|---|---|---|---|"]
    notes = []
    for name, r in results["runs"].items():
        agents = r.get("config", {}).get("seeds", "?")
        mark = ""
        if "wall_note" in r:  # a run whose time was put together from more than one call
            notes.append(f"[{len(notes) + 1}] `{name}`: {r['wall_note']}")
            mark = f" [{len(notes)}]"
        shared = f", one program of {len(r['shared_with'])} runs" if len(r.get("shared_with", [])) > 1 else ""
        lines.append(f"| `{name}` | {agents} | {r['wall_s']:.0f} s{mark}{shared} | {r['card']} |")
    return lines + [line for n in notes for line in ("", n)]


def stopped_lines(results: dict) -> list:
    """Markdown lines naming each run a signal stopped before its last episode (its figures are of the episodes it
    ran); none: no lines."""
    lines = []
    for name, r in results["runs"].items():
        s = r["summary"]
        if s.get("interrupted"):
            of = r.get("config", {}).get("episodes", "?")
            lines.append(
                f"- `{name}` stopped ({s['interrupted']}) after episode {s['episodes']} of {of}: its figures are its "
                f"last 100 episodes of those; the study's command trains it again (from its checkpoint where one "
                "is kept)"
            )
    return [""] + lines if lines else []


def footer(results: dict, names=None) -> list:
    """The lines a study's table ends with: the wall-clock line, the table of runs, the runs a signal stopped, the
    failures (of ``names``)."""
    return (
        ["", wall_clock_line(results)]
        + runs_section(results)
        + stopped_lines(results)
        + failure_section(results, names)
    )
