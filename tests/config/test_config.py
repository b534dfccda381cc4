"""Bad config values stop before any work, with a message naming the key and the value."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Any

import pytest
import yaml
from hydra import compose as compose_config
from hydra import initialize_config_module
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from jaxcur.config import (
    BENCH_QUICK,
    SWEPT,
    BenchConfig,
    ExperimentConfig,
    Fig5Config,
    GridConfig,
    ReevalConfig,
    SweepConfig,
    from_mapping,
)
from jaxcur.config.hydra import schema
from jaxcur.core.checks import SEEDS, ConfigError, fail, host_cores
from jaxcur.core.params import AgentConfig, WorldConfig, agent_params, check_steps

CONFIGS = Path(__file__).resolve().parents[2] / "jaxcur" / "configs"

BAD = [
    ({"world": {"n_blocks": 1}}, "world.n_blocks=1"),
    ({"world": {"n_blocks": 0}}, "world.n_blocks=0"),
    ({"world": {"n_blocks": 2.5}}, "world.n_blocks=2.5"),
    ({"world": {"n_blocks": True}}, "world.n_blocks=True"),
    ({"world": {"n_blocks": 17}}, "world.n_blocks=17"),  # compiles for minutes
    ({"world": {"max_height": 1}}, "world.max_height=1"),
    ({"world": {"max_height": 9}}, "world.max_height=9"),  # above n_blocks (8)
    ({"world": {"n_blocks": 4, "max_height": 5}}, "world.max_height=5"),
    ({"world": {"max_height": 2.5}}, "world.max_height=2.5"),
    ({"world": {"max_height": True}}, "world.max_height=True"),
    ({"world": {"floor_actions": 0}}, "world.floor_actions=0"),
    ({"world": {"floor_actions": 7}}, "world.floor_actions=7"),
    ({"world": {"floor_actions": 1.5}}, "world.floor_actions=1.5"),
    ({"world": {"max_height": "3"}}, "world.max_height='3'"),
    ({"agent": {"alpha": 0.0}}, "agent.alpha=0.0"),
    ({"agent": {"alpha": -1}}, "agent.alpha=-1"),
    ({"agent": {"alpha": math.nan}}, "agent.alpha=nan"),
    ({"agent": {"alpha": "big"}}, "agent.alpha='big'"),
    ({"agent": {"alpha": 1e-46}}, "agent.alpha=1e-46"),  # 0 in float32
    ({"agent": {"alpha": 1e39}}, "agent.alpha=1e+39"),  # inf in float32
    ({"agent": {"alpha": 1e-20}}, "agent.alpha=1e-20"),  # 1/alpha^2 overflows float32
    ({"agent": {"alpha": 1e-160}, "dtype": "float64"}, "agent.alpha=1e-160"),
    ({"agent": {"gamma": 1.0}}, "agent.gamma=1.0"),
    ({"agent": {"gamma": -0.1}}, "agent.gamma=-0.1"),
    ({"agent": {"transition_lr": 0.0}}, "agent.transition_lr=0.0"),
    ({"agent": {"transition_lr": 1.5}}, "agent.transition_lr=1.5"),
    ({"agent": {"reward": "surprise"}}, "agent.reward='surprise'"),
    ({"agent": {"lspi_max_iter": 0}}, "agent.lspi_max_iter=0"),
    ({"steps": 0}, "steps=0"),
    ({"seeds": 0}, "seeds=0"),
    ({"seeds": -3}, "seeds=-3"),
    ({"seed": -1}, "seed=-1"),
    ({"seed": 2**32}, "seed=4294967296"),  # jax.random.key(2**32) is key(0) in float32
    ({"seed": 2**32, "dtype": "float64"}, "seed=4294967296"),
    ({"seed": 2**63}, "seed=9223372036854775808"),  # an OverflowError in jax.random.key
    ({"chunk": 0}, "chunk=0"),
    ({"methods": ["curiosity", "greedy"]}, "methods='greedy'"),
    ({"methods": []}, "methods=[]"),
    ({"methods": "curiosity"}, "methods='curiosity'"),
    ({"methods": ["random", "random"]}, "methods=['random', 'random']"),
    ({"dtype": "float16"}, "dtype='float16'"),
    ({"agent": {"alhpa": 1.0}}, "unknown config key 'agent.alhpa'"),
    ({"stepz": 10}, "unknown config key 'stepz'"),
    ({"world": 8}, "world=8"),
    ({"seeds": 4, "trace_seeds": [4]}, "trace_seeds=[4]"),
    ({"trace_seeds": [-1]}, "trace_seeds=[-1]"),
    ({"trace_seeds": "0"}, "trace_seeds='0'"),
    ({"trace_seeds": [0, 0]}, "trace_seeds=[0, 0]"),  # the traced rows twice
    ({"seeds": 9, "trace_seeds": [3, 1, 3]}, "(3 is listed more than once)"),
]


@pytest.mark.parametrize(("raw", "named"), BAD, ids=[named for _, named in BAD])
def test_bad_value_is_rejected_by_name(raw: dict, named: str) -> None:
    with pytest.raises(ConfigError) as error:
        from_mapping(ExperimentConfig, raw)
    message = str(error.value)
    assert named in message
    assert "allowed" in message or "expected" in message


def test_defaults_are_the_papers() -> None:
    config = from_mapping(ExperimentConfig, {})
    assert config == ExperimentConfig()
    assert config.world == WorldConfig(n_blocks=8)
    assert config.world.max_height is None and config.world.heights == 8
    assert config.agent == AgentConfig(alpha=1.0, gamma=0.9, transition_lr=None)
    assert config.methods == ("random", "optimistic", "curiosity")
    assert (config.seeds, config.steps) == (500, 2000)


def test_good_values_pass_through() -> None:
    raw = {
        "world": {"n_blocks": 4, "max_height": 3},
        "agent": {"alpha": 0.5, "gamma": 0.0, "transition_lr": 0.1, "reward": "observed"},
        "methods": ["curiosity"],
        "seeds": 3,
        "steps": 7,
        "dtype": "float64",
    }
    config = from_mapping(ExperimentConfig, raw)
    assert config.methods == ("curiosity",)
    assert (config.world.max_height, config.world.heights) == (3, 3)
    assert config.agent.transition_lr == 0.1
    params = agent_params(config.agent)
    assert float(params.transition_lr) == pytest.approx(0.1)
    assert float(agent_params(AgentConfig()).transition_lr) == 0.0  # 0 encodes mu = 1/n


# ----- one config path: the entry points' dataclasses are their Hydra schemas -----------------

JOBS = {  # config name -> the dataclass its schema is
    "fig5": Fig5Config,
    "signals": Fig5Config,
    "robot_world": Fig5Config,
    "search": Fig5Config,
    "sweep": SweepConfig,
    "bench": BenchConfig,
}


def compose(name: str, overrides: list[str]) -> Any:
    """The job config Hydra composes for `name` (the entry points' schemas registered)."""
    import jaxcur.apps.bench
    import jaxcur.apps.fig5
    import jaxcur.apps.sweep  # noqa: F401 (they register their schemas)

    with initialize_config_module(version_base="1.3", config_module="jaxcur.configs"):
        return OmegaConf.to_container(compose_config(config_name=name, overrides=overrides))


@pytest.mark.parametrize("cls", sorted(set(JOBS.values()), key=str), ids=lambda c: c.__name__)
def test_the_schema_is_the_dataclass_with_its_defaults(cls: type) -> None:
    node = schema(cls)
    assert from_mapping(cls, OmegaConf.to_container(node)) == cls()
    assert set(node) == {f.name for f in dataclasses.fields(cls)}
    node.seeds = node.seeds  # writable: Hydra merges overrides into it


@pytest.mark.parametrize("name", sorted(JOBS))
def test_every_config_composes_to_its_dataclass(name: str) -> None:
    job = from_mapping(JOBS[name], compose(name, []))
    assert isinstance(job, JOBS[name])
    if name == "fig5":
        assert job == Fig5Config()  # fig5.yaml sets nothing: every default is the dataclass's
        assert job.experiment == ExperimentConfig()


@pytest.mark.parametrize("name", sorted(JOBS))
def test_a_yaml_holds_only_what_differs_from_the_dataclass(name: str) -> None:
    """Each default has one home, the dataclass: a YAML value equal to it is a second copy."""
    raw = yaml.safe_load((CONFIGS / f"{name}.yaml").read_text())
    raw.pop("defaults", None)
    raw.pop("hydra", None)
    base = dataclasses.asdict(JOBS[name]())

    def same(written: Any, default: Any, key: str) -> list[str]:
        if isinstance(written, dict):
            return [k for sub, v in written.items() for k in same(v, default[sub], f"{key}.{sub}")]
        listed = list(default) if isinstance(default, tuple) else default
        return [key] if written == listed else []

    assert [k for key, v in raw.items() for k in same(v, base[key], key)] == []


BAD_JOBS = [  # (config, override, named): out of range, refused by the dataclass
    ("fig5", "seeds=0", "seeds=0"),
    ("fig5", "cores=0", "cores=0"),
    ("fig5", "progress=yes", "progress='yes'"),
    ("fig5", "progress=1", "progress=1"),
    ("fig5", "objective.metric=speed", "objective.metric='speed'"),
    ("fig5", "objective.method=kl", "objective.method='kl'"),
    ("fig5", "+stepz=3", "unknown config key 'stepz'"),
    ("fig5", "steps=16777216", "steps=16777216"),  # float32 counts are exact below 2^24
    ("fig5", "max_result_gb=-1", "max_result_gb=-1.0"),
    ("sweep", "steps=16777216", "steps=16777216"),
    ("search", "agent.gamma=1.0", "agent.gamma=1.0"),
    ("search", "objective.method=random", "objective.method='random'"),
    ("search", "+objective.goal=1", "unknown config key 'objective.goal'"),
    ("sweep", "grid.alpha=[]", "grid.alpha=[]"),
    ("sweep", "grid.gamma=[1.0]", "grid.gamma=[1.0]"),
    ("sweep", "grid.alpha=[0,1]", "grid.alpha=[0.0, 1.0] is not allowed: its value 0.0: expected"),
    ("sweep", "grid.alpha=[1e-20]", "grid.alpha=[1e-20] is not allowed: its value 1e-20"),
    ("sweep", "grid.alpha=[1,1]", "grid.alpha=[1.0, 1.0] is not allowed: expected each value"),
    ("sweep", "grid.alpha=[1,1.0]", "(1.0 is listed more than once)"),
    ("sweep", "grid.transition_lr=[null,0.5,null]", "(None is listed more than once)"),
    ("fig5", "seed=4294967296", "seed=4294967296"),
    ("fig5", "reeval.seed=4294967296", "reeval.seed=4294967296"),
    ("sweep", "seed=4294967296", "seed=4294967296"),
    ("sweep", "grid.alpha=null", None),  # not swept: fine
    ("sweep", "trace_seeds=[0]", "trace_seeds=[0]"),
    ("sweep", "progress=on", "progress='on'"),
    ("sweep", "+grid.beta=[1]", "unknown config key 'grid.beta'"),
    ("bench", "seeds=[0]", "seeds=[0]"),
    ("bench", "seeds=[64,64]", "seeds=[64, 64]"),
    ("bench", "devices=0", "devices=0"),
    ("bench", "quick=yes", "quick='yes'"),
    ("bench", "methods=[]", "methods=[]"),
    ("bench", "+foo=1", "unknown config key 'foo'"),
]


@pytest.mark.parametrize(("name", "override", "named"), BAD_JOBS)
def test_a_bad_job_value_is_refused_by_name(name: str, override: str, named: str | None) -> None:
    raw = compose(name, [override])
    if named is None:
        from_mapping(JOBS[name], raw)
        return
    with pytest.raises(ConfigError) as error:
        from_mapping(JOBS[name], raw)
    assert named in str(error.value)
    assert "allowed" in str(error.value)


def test_steps_stop_below_the_dtypes_exact_counts_and_int32() -> None:
    check_steps(2**24 - 1, 250, "float32")
    with pytest.raises(ConfigError, match=r"steps=16777216 .*dtype=float32.*dtype=float64"):
        check_steps(2**24, 250, "float32")
    check_steps(2**31 - 1 - 250, 250, "float64")
    with pytest.raises(ConfigError, match=r"steps=2147483398 .*steps \+ chunk <= 2147483647"):
        check_steps(2**31 - 250, 250, "float64")


@pytest.mark.parametrize(
    ("name", "override"),
    [
        ("fig5", "seeds=abc"),  # wrong type
        ("fig5", "agent.alhpa=1"),  # unknown key
        ("fig5", "cores=1.5"),
        ("search", "objective.goal=1"),
        ("sweep", "grid.alpha=[big]"),
        ("sweep", "grid.beta=[1]"),
        ("bench", "steps=abc"),
        ("bench", "seeds=[a]"),
    ],
)
def test_a_wrong_type_or_unknown_key_is_refused_when_hydra_composes(
    name: str, override: str
) -> None:
    with pytest.raises(ConfigCompositionException) as error:
        compose(name, [override])
    assert override.split("=")[0] in str(error.value) + str(error.value.__cause__)


def test_a_bool_is_exactly_true_or_false() -> None:
    assert from_mapping(Fig5Config, {"progress": False}).progress is False
    for value in ("yes", 1, 0, "true", None):
        with pytest.raises(ConfigError, match="expected true or false"):
            from_mapping(Fig5Config, {"progress": value})
    node = schema(BenchConfig)
    node.quick = "yes"  # the schema leaves a bool untyped, so from_mapping sees what was typed
    with pytest.raises(ConfigError, match="quick='yes'"):
        from_mapping(BenchConfig, OmegaConf.to_container(node))


def test_from_mapping_builds_nested_dataclasses_and_tuples() -> None:
    job = from_mapping(
        SweepConfig,
        {"grid": {"gamma": None, "transition_lr": [None]}, "methods": ["kl"], "agent": {}},
    )
    assert job.grid == GridConfig(gamma=None, transition_lr=(None,))
    assert job.grid.items() == {"alpha": (0.3, 1.0, 3.0), "transition_lr": (None,)}
    assert job.methods == ("kl",) and job.trace_seeds == ()
    assert job.experiment == ExperimentConfig(methods=("kl",), trace_seeds=())
    with pytest.raises(ConfigError, match="grid="):
        GridConfig(alpha=None, gamma=None, transition_lr=None)  # nothing swept
    with pytest.raises(ConfigError, match=r"^world=3 is not allowed"):
        from_mapping(SweepConfig, {"world": 3})
    with pytest.raises(ConfigError, match=r"unknown config key 'agent\.beta'"):
        from_mapping(SweepConfig, {"agent": {"beta": 1}})


def test_bench_settings_apply_quick() -> None:
    assert BenchConfig().settings()["seeds"] == (1, 64, 256, 1024, 4096)
    quick = BenchConfig(quick=True, dtype="float64").settings()
    expected = dataclasses.asdict(BenchConfig(dtype="float64")) | BENCH_QUICK
    del expected["quick"]
    assert quick == expected  # quick's values, the rest as set (dtype)


def test_a_tuple_is_shown_as_the_list_it_was_written_as() -> None:
    with pytest.raises(ConfigError, match=r"^x=\[1, 2\] is not allowed: no"):
        fail("x", (1, 2), "no")


def test_the_swept_keys_are_the_grid_and_the_agent_fields() -> None:
    from jaxcur.analysis import sweep_tables
    from jaxcur.config import jobs

    assert tuple(f.name for f in dataclasses.fields(GridConfig)) == SWEPT
    assert set(SWEPT) <= {f.name for f in dataclasses.fields(AgentConfig)}
    assert jobs.SWEPT is SWEPT and sweep_tables.SWEPT is SWEPT


@pytest.mark.parametrize(
    "override", ["grid.alpha=[0,1]", "grid.gamma=[0.5,1.0]", "grid.transition_lr=[null,2]"]
)
def test_a_bad_grid_value_is_named_by_the_grid_key_typed(override: str) -> None:
    with pytest.raises(ConfigError) as error:
        from_mapping(SweepConfig, compose("sweep", [override]))
    key = override.split("=")[0]
    assert str(error.value).startswith(f"{key}=[")
    assert "agent." not in str(error.value)  # the user typed grid.*, not agent.*


def test_a_sweep_with_a_bad_grid_value_stops_naming_its_key(tmp_path: Path) -> None:
    from tests import entry

    done = entry.run("sweep", "grid.alpha=[0,1]", "progress=false", f"hydra.run.dir={tmp_path}")
    assert done.returncode == 2
    assert "error: bad config: grid.alpha=[0.0, 1.0] is not allowed: its value 0.0" in done.stderr
    assert "agent.alpha" not in done.stderr
    assert not (tmp_path / "RUN.json").exists() and not (tmp_path / "DONE.json").exists()


def test_cores_are_at_most_the_cpus_there_are() -> None:
    cpus = host_cores()
    assert from_mapping(Fig5Config, {"cores": cpus}).cores == cpus
    with pytest.raises(ConfigError) as error:
        from_mapping(Fig5Config, {"cores": cpus + 1})
    assert str(error.value).startswith(f"cores={cpus + 1} is not allowed")
    assert f"at most the {cpus} CPUs" in str(error.value)


def test_host_cores_are_the_cpus_this_process_may_use(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 3}, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    assert host_cores() == 2  # an affinity mask of 2 CPUs on a 64-CPU machine
    with pytest.raises(ConfigError, match=r"^cores=3 is not allowed: expected at most the 2 CPUs"):
        from_mapping(Fig5Config, {"cores": 3})


def test_seeds_are_those_jax_random_key_holds_whole() -> None:
    assert from_mapping(ExperimentConfig, {"seed": SEEDS - 1}).seed == SEEDS - 1
    with pytest.raises(ConfigError) as error:
        from_mapping(ExperimentConfig, {"seed": SEEDS})
    assert f"expected an integer in [0, {SEEDS - 1}]" in str(error.value)
    with pytest.raises(ConfigError, match=r"^reeval\.seed=-1 is not allowed"):
        from_mapping(Fig5Config, {"reeval": {"seed": -1}})


def test_the_reevaluation_seed_after_the_largest_is_0() -> None:
    from jaxcur.apps.reevaluate import fresh_seed

    assert fresh_seed(Fig5Config(seed=7)) == 8
    assert fresh_seed(Fig5Config(seed=SEEDS - 1)) == 0  # not 2**32, which key() cannot hold
    assert fresh_seed(Fig5Config(seed=7, reeval=ReevalConfig(seed=3))) == 3
