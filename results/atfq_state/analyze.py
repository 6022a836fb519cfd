"""Summaries and tests behind docs/published-code-differences.md, computed with the project's own
analysis (app.services.analysis.group_statistics) over the per-trial CSVs of results/table1 and results/atfq_state.

Run from the repository root: .venv/bin/python results/atfq_state/analyze.py
Every statistic is over the trials that found the optimal policy (as Table 1).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from scipy.stats import mannwhitneyu, norm, wilcoxon

from app.services.analysis.group_statistics import dunn_holm, kruskal_wallis

ROOT = Path(__file__).resolve().parents[2]
TABLE1 = ROOT / "results" / "table1"
HERE = ROOT / "results" / "atfq_state"
NOT_COUNTERS = {"trial", "seed", "optimal_found", "seconds"}
TABLE1_COUNTERS = ("deaths", "btfqs", "recordings", "atfqs", "steps")
# The paper's Table 1 (conservative, 1000 trials): mean of each counter (README, "Reproducing").
PAPER = {
    "parenting": {"deaths": 0.07, "btfqs": 26.25, "recordings": 1.59, "atfqs": 1.32, "steps": 37.72},
    "jpal": {"deaths": 0.04, "btfqs": 31.12, "recordings": 1.97, "atfqs": 1.63, "steps": 41.94},
    "jpal-ha": {"deaths": 0.02, "btfqs": 25.92, "recordings": 1.76, "atfqs": 1.47, "steps": 37.76},
}
PAPER_P = 1e-5  # the paper: Parenting's training deaths exceed JPAL-HA's, Dunn/Holm p < 1e-5


def optimal_rows(path: Path) -> list[dict[str, str]]:
    return [row for row in csv.DictReader(path.open()) if row["optimal_found"] == "True"]


def values(rows: list[dict[str, str]], counter: str) -> list[float]:
    return [float(row[counter]) for row in rows]


def mean_and_se(data: list[float]) -> tuple[float, float, float]:
    n = len(data)
    mean = sum(data) / n
    sd = math.sqrt(sum((x - mean) ** 2 for x in data) / n)  # population s.d., as the paper
    return mean, sd, math.sqrt(sum((x - mean) ** 2 for x in data) / (n - 1)) / math.sqrt(n)


def relaxed_rows() -> None:
    print("## relaxed JPAL-HA, 1000 trials, seed 2024: mean ± population s.d. (optimal trials)")
    sources = {"recorded": TABLE1 / "jpal-ha-relaxed.csv", "current": HERE / "jpal-ha-relaxed-current.csv"}
    recorded_copy = HERE / "jpal-ha-relaxed-recorded.csv"
    if recorded_copy.exists():
        sources["recorded (re-run)"] = recorded_copy
    for mode, path in sources.items():
        if not path.exists():
            print(f"{mode}: {path.name} missing")
            continue
        everything = list(csv.DictReader(path.open()))
        rows = optimal_rows(path)
        counters = [name for name in rows[0] if name not in NOT_COUNTERS]
        cells = [f"{c} {mean_and_se(values(rows, c))[0]:.3f} ± {mean_and_se(values(rows, c))[1]:.3f}" for c in counters]
        asked, attempts = sum(values(rows, "atfqs")), sum(values(rows, "atfq_trials"))
        per_trial = [float(r["atfqs"]) / float(r["atfq_trials"]) for r in rows if float(r["atfq_trials"]) > 0]
        print(f"{mode} (n={len(rows)} of {len(everything)}): " + "; ".join(cells))
        print(
            f"  asked per attempt: {asked / attempts:.3f} (total atfqs / total atfq_trials), "
            f"{sum(per_trial) / len(per_trial):.3f} (mean of per-trial ratios over {len(per_trial)} trials with an attempt)"
        )
    if (HERE / "jpal-ha-relaxed-current.csv").exists():
        recorded = values(list(csv.DictReader(sources["recorded"].open())), "atfqs")
        current = values(list(csv.DictReader(sources["current"].open())), "atfqs")
        # trial i of both runs starts from the same generators (seed, i): paired samples
        print(
            f"ATFQs recorded vs current: Mann-Whitney p {mannwhitneyu(recorded, current).pvalue:.3g}, "
            f"Wilcoxon signed-rank (paired by trial) p {wilcoxon(recorded, current).pvalue:.3g}"
        )


def conservative_check() -> None:
    print("## conservative Table 1, --atfq-state current: |mean - paper| <= 3 SE + 5 % of the paper")
    for algorithm, paper in PAPER.items():
        path = HERE / f"{algorithm}-conservative-current.csv"
        if not path.exists():
            print(f"{algorithm}: {path.name} missing")
            continue
        rows = optimal_rows(path)
        for counter in TABLE1_COUNTERS:
            mean, sd, se = mean_and_se(values(rows, counter))
            tolerance = 3 * se + 0.05 * paper[counter]
            verdict = "ok" if abs(mean - paper[counter]) <= tolerance else "OUTSIDE"
            print(
                f"{algorithm} {counter}: {mean:.3f} ± {sd:.3f} (paper {paper[counter]}, "
                f"|diff| {abs(mean - paper[counter]):.3f}, tolerance {tolerance:.3f}) {verdict}"
            )
        print(f"{algorithm}: n = {len(rows)} optimal of {len(list(csv.DictReader(path.open())))}")


def significance() -> None:
    print("## training deaths across the three algorithms, results/table1 (conservative, optimal trials)")
    samples = {a: values(optimal_rows(TABLE1 / f"{a}-conservative.csv"), "deaths") for a in PAPER}
    for name, data in samples.items():
        print(f"{name}: n {len(data)}, mean {sum(data) / len(data):.4f}")
    kruskal = kruskal_wallis(samples)
    print(f"Kruskal-Wallis H {kruskal.h:.3f}, df {kruskal.df}, p {kruskal.p:.3g}")
    dunn = dunn_holm(samples)
    for a, b, raw, holm in dunn.pairs():
        print(f"Dunn {a} vs {b}: raw p {raw:.3g}, Holm p {holm:.3g}")
    raw = next(r for a, b, r, _ in dunn.pairs() if {a, b} == {"parenting", "jpal-ha"})
    holm = next(h for a, b, _, h in dunn.pairs() if {a, b} == {"parenting", "jpal-ha"})
    # Dunn's z for a pair grows with sqrt(n) when the effect (the mean-rank difference as a
    # fraction of the pooled rank s.d.) stays the same and every group has n trials. Holm
    # multiplies the smallest of the three raw p-values by 3, so the pair needs raw p < 1e-5 / 3.
    z_now = norm.isf(raw / 2)
    z_needed = norm.isf(PAPER_P / 3 / 2)
    n_now = len(samples["parenting"])
    print(
        f"Parenting vs JPAL-HA: z {z_now:.3f} now (Holm p {holm:.3g}); Holm p < {PAPER_P:g} needs z > {z_needed:.3f}, "
        f"i.e. about {n_now * (z_needed / z_now) ** 2:.0f} trials per algorithm at the same effect"
    )


if __name__ == "__main__":
    relaxed_rows()
    conservative_check()
    significance()
