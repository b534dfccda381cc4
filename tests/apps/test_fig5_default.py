"""The default Fig. 5 run shows what the paper shows (slow: 3 methods x 500 seeds x 2000 steps)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from jaxcur.analysis import compare
from tests.apps.test_fig5 import fig5


@pytest.mark.slow
def test_default_run_orders_curiosity_optimistic_random(tmp_path: Path) -> None:
    done = fig5(f"hydra.run.dir={tmp_path}")
    assert done.returncode == 0, done.stderr
    curves = pd.read_csv(tmp_path / "curves.csv")
    final = curves[curves["step"] == 2000].set_index("method")
    assert (final["n_seeds"] == 500).all()
    curiosity, optimistic, random = (final.loc[m] for m in ("curiosity", "optimistic", "random"))
    assert curiosity["distance_hi"] < optimistic["distance_lo"]
    assert optimistic["distance_hi"] < random["distance_lo"]
    # the paper's early claim, paired over the shared seeds (SPEC §2: to about step 60)
    groups, _ = compare.read_groups([tmp_path])
    curves = compare.paired_curves(groups, resamples=2000, seed=0)
    paired = curves[(curves["group"] == "curiosity") & (curves["baseline"] == "optimistic")]
    assert paired["paired"].all()
    paired = paired.set_index("step")
    assert (paired.loc[10:40, "lo"] > 0).all(), "optimistic should lead early"
    assert (paired.loc[150:, "hi"] < 0).all(), "curiosity should lead for good"
