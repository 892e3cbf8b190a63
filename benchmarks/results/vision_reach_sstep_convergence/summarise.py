"""Per-seed table of an arm_reach_vision sweep: eval success, the worst held-out distance, the S-step's
steps per iteration and the minutes of training (sum of seconds.total).

    python benchmarks/results/vision_reach_sstep_convergence/summarise.py RUN [RUN ...]
"""

import json
import sys
from pathlib import Path
from statistics import median


def row(run: Path) -> str:
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip()]
    seed = json.loads((run / "config.json").read_text())["seed"]
    train = json.loads((run / "eval_train.json").read_text())["overall"]
    test = json.loads((run / "eval_test.json").read_text())["overall"]
    steps = [r["policy_sstep_steps"] for r in records if "policy_sstep_steps" in r]
    minutes = sum(r["seconds"]["total"] for r in records) / 60
    step_text = f"{min(steps)}-{max(steps)} (median {median(steps[1:]):.0f} after iteration 0)" if steps else "1000 each"
    return (f"{seed:>4}  {100 * train['success_rate']:5.0f} % / {100 * test['success_rate']:3.0f} %   "
            f"worst held-out {100 * test['max_final_distance']:4.1f} cm   S-step steps {step_text:<32} "
            f"{minutes:5.1f} min")


if __name__ == "__main__":
    print("seed  train / held-out   worst held-out distance   S-step steps per iteration            training")
    for path in sys.argv[1:]:
        print(row(Path(path)))
