"""Bad config values stop before any work, with a message naming the key and the value."""

from __future__ import annotations

import math

import pytest

from jaxcur.config import AgentConfig, ConfigError, ExperimentConfig, WorldConfig, agent_params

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
    ({"chunk": 0}, "chunk=0"),
    ({"methods": ["curiosity", "greedy"]}, "methods='greedy'"),
    ({"methods": []}, "methods=()"),
    ({"methods": "curiosity"}, "methods='curiosity'"),
    ({"methods": ["random", "random"]}, "methods=['random', 'random']"),
    ({"dtype": "float16"}, "dtype='float16'"),
    ({"agent": {"alhpa": 1.0}}, "unknown config key 'agent.alhpa'"),
    ({"stepz": 10}, "unknown config key 'stepz'"),
    ({"world": 8}, "world=8"),
    ({"seeds": 4, "trace_seeds": [4]}, "trace_seeds=(4,)"),
    ({"trace_seeds": [-1]}, "trace_seeds=(-1,)"),
    ({"trace_seeds": "0"}, "trace_seeds='0'"),
]


@pytest.mark.parametrize(("raw", "named"), BAD, ids=[named for _, named in BAD])
def test_bad_value_is_rejected_by_name(raw: dict, named: str) -> None:
    with pytest.raises(ConfigError) as error:
        ExperimentConfig.from_dict(raw)
    message = str(error.value)
    assert named in message
    assert "allowed" in message or "expected" in message


def test_defaults_are_the_papers() -> None:
    config = ExperimentConfig.from_dict({})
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
    config = ExperimentConfig.from_dict(raw)
    assert config.methods == ("curiosity",)
    assert (config.world.max_height, config.world.heights) == (3, 3)
    assert config.agent.transition_lr == 0.1
    params = agent_params(config.agent)
    assert float(params.transition_lr) == pytest.approx(0.1)
    assert float(agent_params(AgentConfig()).transition_lr) == 0.0  # 0 encodes mu = 1/n
