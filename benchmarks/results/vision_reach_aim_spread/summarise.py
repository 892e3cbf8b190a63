"""Per seed of an arm_reach_vision sweep (bench_seeds.py --eval): training and held-out success of
the 3-episode evaluations, the worst final distance, and per condition the mean final distance (cm).

    python summarise.py SWEEP_DIR          # the folder holding seedNNN/ run folders
"""

import json
import sys
from pathlib import Path


def summary(run: Path) -> str:
    lines = []
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    minutes = sum(r["seconds"]["total"] for r in records) / 60
    row = [f"{run.name}  {len(records)} it  {minutes:.1f} min"]
    for split in ("train", "test"):
        path = run / f"eval_{split}.json"
        if not path.exists():
            row.append(f"{split}: not evaluated")
            continue
        result = json.loads(path.read_text())
        overall = result["overall"]
        row.append(f"{split} {100 * overall['success_rate']:.0f}% of {overall['episodes']} "
                   f"(max {100 * overall['max_final_distance']:.1f} cm)")
        distances = "  ".join(f"{100 * c['mean_final_distance']:.1f}/{c['success_rate']:.2f}"
                              for c in result["per_condition"])
        lines.append(f"  {split:5s} {distances}")
    return "   ".join(row) + "\n" + "\n".join(lines)


if __name__ == "__main__":
    for run in sorted(p for p in Path(sys.argv[1]).glob("seed*") if (p / "metrics.jsonl").exists()):
        print(summary(run))
