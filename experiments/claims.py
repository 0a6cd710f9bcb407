"""Every claim of the paper against our measurements: a difference, its 95 % bootstrap interval, a verdict.

    python -m experiments.claims --table2 experiments/results/table2/readings-default \\
        --alternative layout-through=experiments/results/table2/layout-through ... \\
        --figures experiments/results/figures_8_to_10 --table3 experiments/results/table3/h100.json \\
        --out experiments/results/claims

A claim "A > B" is **confirmed** where the 95 % interval of mean(A) - mean(B) lies above 0, **refuted**
where it lies below 0, and **inconclusive** where it holds 0. Intervals are percentile bootstraps
over seeds (each group resampled on its own, 10,000 draws, a fixed key), so they need no
assumption of normality; with ten seeds they are a little narrower than a t interval would be.
PER's cell is the best of its alpha sweep by mean accuracy, as in the paper, a choice made after
the fact that favours PER slightly. Writes ``claims.md`` and ``claims.json`` under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

from experiments import table2_report as table2
from experiments.study_results import read_results

DRAWS = 10_000
ORDER = ("netm", "ntm", "per", "uniform")  # the paper's ranking, best first
# Table 2's claimed orderings: each adjacent pair of the ranking, and each method against plain replay.
PAIRS = (("netm", "ntm"), ("ntm", "per"), ("per", "uniform"), ("netm", "uniform"), ("ntm", "uniform"))


def _resampled_means(x, rng):
    """DRAWS bootstrap means of the sample ``x`` (each draw: len(x) values with replacement)."""
    return x[rng.integers(0, len(x), (DRAWS, len(x)))].mean(axis=1)


def _interval(point: float, draws, level: float):
    q = 100 * (1 - level) / 2
    return float(point), float(np.percentile(draws, q)), float(np.percentile(draws, 100 - q))


def mean_interval(x, seed: int = 0, level: float = 0.95):
    """(mean, lo, hi): the mean of ``x`` and its percentile-bootstrap interval."""
    x = np.asarray(x, float)
    return _interval(x.mean(), _resampled_means(x, np.random.default_rng(seed)), level)


def diff_interval(a, b, seed: int = 0, level: float = 0.95):
    """(mean(a) - mean(b), lo, hi), each sample resampled on its own (unpaired)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    rng = np.random.default_rng(seed)
    da = _resampled_means(a, rng)  # a's draws first, then b's: the same stream as ever
    return _interval(a.mean() - b.mean(), da - _resampled_means(b, rng), level)


def verdict(lo: float, hi: float) -> str:
    return "confirmed" if lo > 0 else "refuted" if hi < 0 else "inconclusive"


def cells(results: dict) -> dict:
    """(algo, replay, scenario) -> per-seed last-100 figures of the table's cell (PER: its best alpha)."""
    out = {}
    for algo in table2.ALGOS:
        for replay in table2.REPLAYS:
            for scenario in table2.SCENARIOS:
                e = table2.entry(results, algo, replay, scenario)
                if e is not None and "per_seed" in e["final_100"]["accuracy"]:
                    out[(algo, replay, scenario)] = {
                        k: e["final_100"][k]["per_seed"] for k in ("accuracy", "safe_rate", "reward")
                    }
    return out


def table2_claims(results: dict, metric: str = "accuracy") -> list:
    """One row per claimed ordering and (algorithm, scenario) that the grid holds both sides of."""
    c = cells(results)
    rows = []
    for algo in table2.ALGOS:
        for scenario in table2.SCENARIOS:
            for better, worse in PAIRS:
                a, b = c.get((algo, better, scenario)), c.get((algo, worse, scenario))
                if a is None or b is None:
                    continue
                d, lo, hi = diff_interval(a[metric], b[metric])
                pa, pb = (table2.PAPER[(algo, r)][list(table2.SCENARIOS).index(scenario)][1] for r in (better, worse))
                rows.append(
                    {
                        "claim": f"{table2.method_name(algo, better)} > {table2.method_name(algo, worse)}",
                        "scenario": scenario,
                        "metric": metric,
                        "paper_diff": pa - pb,
                        "diff": d,
                        "lo": lo,
                        "hi": hi,
                        "seeds": (len(a[metric]), len(b[metric])),
                        "verdict": verdict(lo, hi),
                    }
                )
    return rows


def cell_lines(results: dict) -> list:
    lines = ["| method | scenario | accuracy (95 % interval) | paper | safe rate (95 % interval) | paper | seeds |"]
    lines.append("|---|---|---|---|---|---|---|")
    for (algo, replay, scenario), v in cells(results).items():
        m, lo, hi = mean_interval(v["accuracy"])
        s, slo, shi = mean_interval(v["safe_rate"])
        p = table2.PAPER[(algo, replay)][list(table2.SCENARIOS).index(scenario)]
        lines.append(
            f"| {table2.method_name(algo, replay)} | {scenario} | {100 * m:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] | "
            f"{p[1]:.1f} % | {100 * s:.2f} % [{100 * slo:.2f}, {100 * shi:.2f}] | {p[2]:.2f} % | {len(v['accuracy'])} |"
        )
    return lines


def claim_lines(rows: list) -> list:
    lines = ["| claim | scenario | paper (points) | ours (points, 95 % interval) | verdict |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['claim']} | {r['scenario']} | {r['paper_diff']:+.1f} | "
            f"{100 * r['diff']:+.1f} [{100 * r['lo']:+.1f}, {100 * r['hi']:+.1f}] | {r['verdict']} |"
        )
    return lines


def figure_claims(fig: dict) -> list:
    """GSR against OSR (Figure 9 and its collision counts) and the rising high-reward share (Figure 8)."""
    rows = []
    runs = fig.get("runs", {})
    osr, gsr = runs.get("netm-sac-osr-dynamic"), runs.get("netm-sac-gsr-dynamic")
    if osr and gsr and "per_seed" in osr["summary"]["final_100"]["accuracy"]:
        acc = [r["summary"]["final_100"]["accuracy"]["per_seed"] for r in (gsr, osr)]
        d, lo, hi = diff_interval(*acc)
        rows.append(
            dict(
                claim="GSR > OSR in accuracy (Figure 9, NETM-SAC, scenario 2, last 100 of 2000 episodes)",
                paper="higher",
                ours=f"{100 * d:+.1f} points [{100 * lo:+.1f}, {100 * hi:+.1f}]",
                verdict=verdict(lo, hi),
            )
        )
    counts = fig.get("collision_episodes", {})
    for kind, paper in (("training", "3 (GSR) against 170 (OSR)"), ("greedy", "")):
        if "osr" in counts and "gsr" in counts and kind in counts["osr"]:
            d, lo, hi = diff_interval(counts["osr"][kind], counts["gsr"][kind])  # the claim: OSR collides more
            g, o = np.mean(counts["gsr"][kind]), np.mean(counts["osr"][kind])
            of = counts["osr"].get(f"{kind}_episodes")
            rows.append(
                dict(
                    claim=f"GSR safer than OSR: episodes with a collision, {kind} (of {of} a seed)",
                    paper=paper or "not reported",
                    ours=f"GSR {g:.1f}, OSR {o:.1f} a seed; OSR - GSR {d:+.1f} [{lo:+.1f}, {hi:+.1f}]",
                    verdict=verdict(lo, hi),
                )
            )
    share = fig.get("figure8_share", {})
    if "0-500" in share and "2000+" in share:
        d, lo, hi = diff_interval(share["2000+"]["per_seed"], share["0-500"]["per_seed"])
        early, late = (mean_interval(share[k]["per_seed"]) for k in ("0-500", "2000+"))
        rows.append(
            dict(
                claim="NETM's high-reward share rises over training (Figure 8, scenario 2, 3000 episodes)",
                paper="0.2-0.3 (episodes 0-500) to about 0.6 (after 2000)",
                ours=f"{early[0]:.2f} [{early[1]:.2f}, {early[2]:.2f}] to "
                f"{late[0]:.2f} [{late[1]:.2f}, {late[2]:.2f}]; rise {d:+.2f} [{lo:+.2f}, {hi:+.2f}]",
                verdict=verdict(lo, hi),
            )
        )
    return rows


def table3_claims(t3: dict) -> list:
    """Table 3's cost ordering from one timing run (no interval: a benchmark, the spread of its repeats is small)."""
    total = {(r["algo"], r["replay"]): r["total_ms"] for r in t3["rows"]}
    rows = []
    if all((("ddpg", r) in total) for r in ("per", "netm", "uniform")):
        ok = total[("ddpg", "per")] > max(total[("ddpg", "netm")], total[("ddpg", "uniform")])
        rows.append(
            dict(
                claim="PER-DDPG costs the most per step; NETM-DDPG less than PER-DDPG (Table 3)",
                paper="PER 1456 > NETM 1356 > plain 1306 (its unit)",
                ours=f"PER {total[('ddpg', 'per')]:.3f} ms, NETM {total[('ddpg', 'netm')]:.3f}, plain "
                f"{total[('ddpg', 'uniform')]:.3f} ({t3['meta']['device']})",
                verdict="confirmed" if ok else "refuted",
            )
        )
    return rows


def summary_lines(rows: list) -> list:
    lines = ["| claim | the paper | ours | verdict |", "|---|---|---|---|"]
    lines += [f"| {r['claim']} | {r['paper']} | {r['ours']} | {r['verdict']} |" for r in rows]
    return lines


def tally(rows: list) -> str:
    n = {v: sum(r["verdict"] == v for r in rows) for v in ("confirmed", "refuted", "inconclusive")}
    return f"{n['confirmed']} confirmed, {n['refuted']} refuted, {n['inconclusive']} inconclusive"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--table2", required=True, help="the default readings' Table 2 folder")
    p.add_argument("--alternative", nargs="*", default=[], metavar="NAME=DIR", help="Table 2 folders of other readings")
    p.add_argument("--figures", help="the Figures 8-10 folder")
    p.add_argument("--table3", help="a Table 3 results file (experiments.table3's JSON)")
    p.add_argument("--out", default="experiments/results/claims")
    args = p.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    grids = {"default": pathlib.Path(args.table2)}
    for item in args.alternative:
        name, sep, path = item.partition("=")
        if not sep:
            p.error(f"--alternative {item!r} must be NAME=DIR")
        grids[name] = pathlib.Path(path)
    command = " ".join(sys.argv[1:] if argv is None else argv)
    md, data = (
        ["# The paper's claims, measured", "", f"Made by `python -m experiments.claims {command}`.", ""],
        {"grids": {}},
    )
    for name, folder in grids.items():
        results = read_results(folder, "table2.json")
        rows = table2_claims(results)
        data["grids"][name] = {"folder": str(folder), "sets": results.get("sets", []), "claims": rows}
        sets = " ".join(f"`{s}`" for s in results.get("sets", [])) or "none"
        ran = sorted({r["summary"]["episodes"] for r in results["runs"].values()})
        planned = sorted({r["config"]["episodes"] for r in results["runs"].values()})
        length = f"the last 100 of {'/'.join(map(str, ran))} episodes" + (
            f" (of {'/'.join(map(str, planned))} planned: stopped early)" if ran != planned else ""
        )
        data["grids"][name]["episodes"] = ran
        md += [
            f"## Table 2, {name} readings (`{folder}`; --set {sets}; {length})",
            "",
            *cell_lines(results),
            "",
            f"Orderings (last-100 accuracy): {tally(rows)}.",
            "",
            *claim_lines(rows),
            "",
        ]
    other = []
    if args.figures:
        other += figure_claims(read_results(pathlib.Path(args.figures), "figures.json"))
    if args.table3:
        other += table3_claims(json.loads(pathlib.Path(args.table3).read_text()))
    if other:
        md += ["## Figures 8-9 and Table 3", "", *summary_lines(other), ""]
    data["other"] = other
    (out / "claims.md").write_text("\n".join(md))
    (out / "claims.json").write_text(json.dumps(data, indent=2))
    print("\n".join(md))


if __name__ == "__main__":
    main()
