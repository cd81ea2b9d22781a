"""Fit and load times.

Prints: the time to fit the real data (median and spread over 5 runs), the time to fit a generated dataset
of 100 (kitchen, human, context) groups with both cores, and the time to load a saved model.

Run: ``.venv/bin/python benchmarks/fit.py``
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REAL_DATA

from costmap_learning.config import Config, FitConfig
from costmap_learning.demonstrations.generator import generate_demonstrations, large_generator_config
from costmap_learning.model.cache import fit_from_file
from costmap_learning.model.persistence import load_model, save_model


def main() -> None:
    """Run the three measurements and print them."""
    fit_from_file(None)  # warm imports and caches once, untimed
    with tempfile.TemporaryDirectory() as tmp:
        if REAL_DATA.is_file():
            runs = []
            for _ in range(5):
                start = time.perf_counter()
                model, _ = fit_from_file(REAL_DATA)
                runs.append(time.perf_counter() - start)
            print(
                f"fit real data ({REAL_DATA.name}): median {statistics.median(runs):.3f} s, "
                f"min {min(runs):.3f} s, max {max(runs):.3f} s over 5 runs"
            )
        else:
            print(f"fit real data: skipped, {REAL_DATA} not found")
            model, _ = fit_from_file(None)

        big = Path(tmp) / "groups100.csv"
        generated = generate_demonstrations(large_generator_config(100, seed=0))
        generated.write_csv(big)
        for n_jobs in (2, 1):
            start = time.perf_counter()
            big_model, _ = fit_from_file(big, Config(fit=FitConfig(n_jobs=n_jobs)))
            seconds = time.perf_counter() - start
            print(f"fit {len(big_model.groups)} groups ({len(generated.rows)} rows), n_jobs={n_jobs}: {seconds:.2f} s")

        for name, m in (("real-data", model), ("100-group", big_model)):
            path = save_model(m, Path(tmp) / f"{name}.model.json")
            loads = []
            for _ in range(5):
                start = time.perf_counter()
                load_model(path)
                loads.append(time.perf_counter() - start)
            print(
                f"load saved {name} model ({path.stat().st_size / 1e6:.2f} MB): "
                f"median {statistics.median(loads) * 1e3:.1f} ms over 5 loads"
            )


if __name__ == "__main__":
    main()
