"""The claims table's statistics against hand cases: intervals, verdicts, and the cells read from a grid."""

import numpy as np

from experiments import claims


def test_interval_of_a_constant_is_the_constant():
    assert np.allclose(claims.mean_interval([0.3] * 10), 0.3)


def test_interval_covers_the_mean_and_shrinks_with_more_seeds():
    rng = np.random.default_rng(1)
    few, many = rng.normal(0.5, 0.1, 10), rng.normal(0.5, 0.1, 1000)
    m, lo, hi = claims.mean_interval(few)
    assert lo < m < hi
    _, lo2, hi2 = claims.mean_interval(many)
    assert hi2 - lo2 < (hi - lo) / 3  # about 1 / sqrt(100) as wide
    # The percentile bootstrap of a mean is close to mean +- 1.96 s / sqrt(n) for a large sample.
    half = 1.96 * many.std() / np.sqrt(len(many))
    assert np.isclose(hi2 - lo2, 2 * half, rtol=0.1)


def test_difference_and_verdicts():
    a, b = [0.6, 0.62, 0.58, 0.61], [0.4, 0.42, 0.41, 0.39]
    d, lo, hi = claims.diff_interval(a, b)
    assert np.isclose(d, np.mean(a) - np.mean(b)) and 0 < lo < d < hi
    assert claims.verdict(lo, hi) == "confirmed"
    assert claims.verdict(*claims.diff_interval(b, a)[1:]) == "refuted"
    assert claims.verdict(-0.01, 0.02) == "inconclusive"
    assert claims.diff_interval(a, b) == claims.diff_interval(a, b)  # a fixed key: the same table every time


def _grid(acc):
    """A table2.json of two cells (SAC and NETM-SAC, static) with these per-seed accuracies."""

    def run(replay, values):
        f = {
            k: {"mean": float(np.mean(values)), "std_over_seeds": 0.0, "per_seed": values}
            for k in ("accuracy", "safe_rate", "reward", "success")
        }
        return {"key": ["sac", replay, None, "static"], "summary": {"final_100": f}}

    return {"runs": {f"sac-{r}": run(r, v) for r, v in acc.items()}}


def test_table2_claims_read_the_cells_and_compare_with_the_paper():
    rows = claims.table2_claims(_grid({"netm": [0.5, 0.52, 0.55], "uniform": [0.3, 0.31, 0.29]}))
    assert len(rows) == 1  # the only pair the grid holds both sides of
    r = rows[0]
    assert r["claim"] == "NETM-SAC > SAC" and r["scenario"] == "static"
    assert np.isclose(r["paper_diff"], 70.51 - 61.43)
    assert r["verdict"] == "confirmed" and r["seeds"] == (3, 3)


def test_figure_claims_read_the_counts_and_shares():
    def run(acc):
        return {"summary": {"final_100": {"accuracy": {"per_seed": acc}}}}

    fig = {
        "runs": {"netm-sac-osr-dynamic": run([0.3, 0.32, 0.31]), "netm-sac-gsr-dynamic": run([0.6, 0.61, 0.62])},
        "collision_episodes": {
            "osr": {"training": [80, 78, 75], "training_episodes": 2000},
            "gsr": {"training": [350, 330, 345], "training_episodes": 2000},
        },
        "figure8_share": {"0-500": {"per_seed": [0.6, 0.62, 0.61]}, "2000+": {"per_seed": [0.5, 0.55, 0.52]}},
    }
    rows = {r["claim"].split(" (")[0].split(":")[0]: r for r in claims.figure_claims(fig)}
    assert rows["GSR > OSR in accuracy"]["verdict"] == "confirmed"
    assert rows["GSR safer than OSR"]["verdict"] == "refuted"  # GSR collides in more episodes here
    assert "GSR 341.7, OSR 77.7 a seed" in rows["GSR safer than OSR"]["ours"]
    assert rows["NETM's high-reward share rises over training"]["verdict"] == "refuted"
