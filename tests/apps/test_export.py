"""jaxcur-export: a study's runs read back through a real TensorBoard server's HTTP API."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests import entry
from tests.apps.test_trust import GRID_A, SWEEP, alpha_multirun, script

ROOT = Path(__file__).resolve().parents[2]
pytest.importorskip("tensorboard", reason="the dev extra installs TensorBoard (jaxcur[track])")


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fig5 multirun over alpha (2 runs x 2 methods) and a vectorized sweep (2 points)."""
    root = tmp_path_factory.mktemp("study")
    multirun = alpha_multirun(root / "multi", "hydra/callbacks=failed_jobs")
    assert multirun.returncode == 0, multirun.stderr
    sweep = script("sweep", *GRID_A, *SWEEP, f"hydra.run.dir={root / 'vector'}")
    assert sweep.returncode == 0, sweep.stderr
    return root


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def board(study: Path, tmp_path_factory: pytest.TempPathFactory):
    """The export of `study`, served by TensorBoard: (export dir, base URL, jaxcur-export's run)."""
    out = tmp_path_factory.mktemp("tb") / "board"
    done = entry.run("export", study / "multi", study / "vector", "--tensorboard", out, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    port = free_port()
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tensorboard.main",
            "--logdir",
            str(out),
            "--port",
            str(port),
            "--reload_interval",
            "1",
            "--load_fast",
            "false",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"http://localhost:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                if len(runs(url)) == 6 and len(get(url, "/data/plugin/scalars/tags")) == 6:
                    break
            except OSError:
                pass
            assert time.monotonic() < deadline, "TensorBoard did not serve the 6 runs in 90 s"
            time.sleep(0.5)
        yield out, url, done
    finally:
        server.terminate()
        server.wait(timeout=30)


def get(url: str, path: str, body: dict | None = None):
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(
        url + path, data=data, headers={"Content-Type": "application/json"}
    )
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.loads(response.read())


def runs(url: str) -> list[str]:
    """The runs TensorBoard serves, sorted; "." (OUT itself: the experiment's summary) left out."""
    return sorted(run for run in get(url, "/data/runs") if run != ".")


def test_every_run_and_method_is_a_tensorboard_run(board) -> None:
    _, url, done = board
    assert runs(url) == [
        "multi/0/curiosity",
        "multi/0/random",
        "multi/1/curiosity",
        "multi/1/random",
        "vector/alpha=0.3,gamma=0.9,transition_lr=null/curiosity",
        "vector/alpha=1.0,gamma=0.9,transition_lr=null/curiosity",
    ]
    assert "exported 6 TensorBoard run(s)" in done.stdout


def test_the_curves_are_the_runs_own(board, study: Path) -> None:
    _, url, _ = board
    curves = pd.read_csv(study / "multi" / "1" / "curves.csv")
    rows = curves[curves["method"] == "curiosity"].sort_values("step")
    for tag, column in (("distance/mean", "distance_mean"), ("margin_error/hi", "margin_error_hi")):
        points = get(url, f"/data/plugin/scalars/scalars?run=multi/1/curiosity&tag={tag}")
        steps = [int(step) for _, step, _ in points]
        assert steps == rows["step"].tolist()
        values = np.array([value for _, _, value in points])
        np.testing.assert_allclose(values, rows[column].to_numpy(), rtol=1e-6)  # float32 scalars
    sweep = pd.read_csv(study / "vector" / "curves.csv")
    point = sweep[sweep["alpha"] == 0.3].sort_values("step")
    run = "vector/alpha=0.3,gamma=0.9,transition_lr=null/curiosity"
    (final,) = get(url, f"/data/plugin/scalars/scalars?run={run}&tag=final/distance")
    assert final[1] == 20
    assert final[2] == pytest.approx(point["distance_mean"].iloc[-1], rel=1e-6)


def test_the_parameters_and_finals_are_hparams(board, study: Path) -> None:
    _, url, _ = board
    experiment = get(url, "/data/plugin/hparams/experiment", {"experimentName": ""})
    names = sorted(info["name"] for info in experiment["hparamInfos"])
    # what differs between the exported runs (the sweep has 8 blocks and 4 seeds), and method
    assert names == ["agent.alpha", "method", "seeds", "world.n_blocks"]
    tags = sorted(info["name"]["tag"] for info in experiment["metricInfos"])
    assert tags == ["auc/distance", "final/distance", "final/margin_error"]
    request = {
        "experimentName": "",
        "allowedStatuses": ["STATUS_UNKNOWN", "STATUS_SUCCESS", "STATUS_FAILURE", "STATUS_RUNNING"],
        "colParams": [],
        "startIndex": 0,
        "sliceSize": 100,
    }
    groups = {
        g["name"]: g
        for g in get(url, "/data/plugin/hparams/session_groups", request)["sessionGroups"]
    }
    assert len(groups) == 6
    first = groups["multi/0/random"]
    meta = json.loads((study / "multi" / "0" / "meta.json").read_text())
    assert first["hparams"]["agent.alpha"] == meta["config"]["agent"]["alpha"] == 0.5
    assert first["hparams"]["method"] == "random"
    assert (
        groups["vector/alpha=1.0,gamma=0.9,transition_lr=null/curiosity"]["hparams"]["agent.alpha"]
        == 1.0
    )
    curves = pd.read_csv(study / "multi" / "0" / "curves.csv")
    final = curves[(curves["method"] == "random")]["distance_mean"].iloc[-1]
    values = {m["name"]["tag"]: m["value"] for m in first["metricValues"]}
    assert values["final/distance"] == pytest.approx(final, rel=1e-6)


def test_an_existing_out_is_refused(board, study: Path) -> None:
    out, _, _ = board
    before = sorted(p.name for p in out.rglob("*"))
    done = entry.run("export", study / "multi", "--tensorboard", out, cwd=ROOT)
    assert done.returncode == 2 and f"{out} exists" in done.stderr
    assert sorted(p.name for p in out.rglob("*")) == before
