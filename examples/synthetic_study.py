"""A synthetic data set for `shieldlang analyze`: the paper's study, answered by simulated
participants, written in the CSV format that `shieldlang studio`'s admin page exports.

    python examples/synthetic_study.py study.csv            # 26 participants, seed 0
    shieldlang analyze study.csv --plot figures/

Not real data: each simulated participant has a personal tendency, each factor a mean per
condition shaped loosely like the paper's results (L3 rated highest, Disturbance flat), and
each item that mean plus noise, rounded onto the 7-point scale. Two Disturbance items
("uncanny", "weird") are drawn independently of the factor, so, as in the paper, Disturbance
has a poor Cronbach's alpha with all four items and a good one without those two.
"""

from __future__ import annotations

import argparse
import csv
from datetime import datetime, timedelta

import numpy as np

from shieldlang.studio.store import CSV_COLUMNS
from shieldlang.studio.study import load_study

#: factor -> mean rating under L1, L2, L3, L4.
MEANS: dict[str, tuple[float, float, float, float]] = {
    "Legibility": (4.6, 4.0, 5.5, 3.8),
    "Predictability": (4.5, 4.1, 5.3, 3.9),
    "Expectability": (4.6, 4.0, 5.4, 3.9),
    "Safety": (4.5, 4.2, 5.6, 4.3),
    "Comfort": (4.8, 4.2, 5.5, 4.3),
    "Reliability": (4.6, 4.3, 5.2, 4.6),
    "Sociability": (4.2, 3.9, 4.9, 3.7),
    "Animacy": (3.4, 2.9, 4.2, 3.5),
    "Agency": (4.3, 4.0, 4.9, 4.5),
    "Disturbance": (2.2, 2.3, 2.1, 2.3),
}
UNRELATED = ("uncanny", "weird")


def simulate(participants: int, seed: int) -> list[dict[str, object]]:
    study = load_study("paper")
    rng = np.random.default_rng(seed)
    clock = datetime(2026, 1, 12, 9, 0, 0)
    rows: list[dict[str, object]] = []

    def answer(code: str, position: object, condition: str, questionnaire: str, factor: str, item: str, value: object) -> None:
        nonlocal clock
        clock += timedelta(seconds=int(rng.integers(3, 20)))
        rows.append(
            {
                "participant": code,
                "position": position,
                "condition": condition,
                "questionnaire": questionnaire,
                "factor": factor,
                "item": item,
                "value": value,
                "answered": clock.isoformat(timespec="milliseconds") + "+00:00",
            }
        )

    for index in range(participants):
        code = f"P{index + 1:02d}"
        tendency = rng.normal(0, 0.6)
        answer(code, "", "", "demographics", "age", "age", int(rng.integers(18, 50)))
        answer(code, "", "", "demographics", "gender", "gender", str(rng.choice(["female", "male"])))
        answer(code, "", "", "demographics", "education", "education", str(rng.choice(["bachelor", "master", "doctorate"])))
        answer(code, "", "", "demographics", "robot_experience", "robot_experience", str(rng.choice(["yes", "no"], p=[0.58, 0.42])))
        answer(code, "", "", "bias", "Negative bias", "negative_bias", int(np.clip(np.rint(rng.normal(2.2, 0.9)), 1, 4)))
        for position, condition in enumerate(study.order(index), start=1):
            column = study.conditions.index(condition)
            for questionnaire in study.questionnaires:
                if questionnaire.when != "after-each":
                    continue
                latent: dict[str, float] = {}
                for item in questionnaire.items:
                    factor = item.factor or item.id
                    if factor not in latent:
                        latent[factor] = MEANS[factor][column] + tendency + rng.normal(0, 0.7)
                    level = rng.normal(3.5, 1.7) if item.id in UNRELATED else latent[factor] + rng.normal(0, 0.6)
                    answer(code, position, condition, questionnaire.id, factor, item.id, int(np.clip(np.rint(level), 1, 7)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description="Write a synthetic answer set of the paper's study as CSV.")
    parser.add_argument("output", help="the CSV file to write")
    parser.add_argument("--participants", type=int, default=26, help="how many (default: 26, the paper's)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rows = simulate(args.participants, args.seed)
    with open(args.output, "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=CSV_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {len(rows)} answers of {args.participants} simulated participants to {args.output}")


if __name__ == "__main__":
    main()
