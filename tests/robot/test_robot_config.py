"""The robot's motor, safety and fault configs: a bad value (wrong type or out of range) is
refused when the config is built, naming the dotted key, the value and what is allowed."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from jaxcur.core.checks import ConfigError
from jaxcur.robot.pipeline.motor import MotorConfig
from jaxcur.robot.pipeline.safety import SafetyConfig
from jaxcur.robot.simtools.faults import FAULT_KINDS, FaultConfig
from tests import entry

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("field", "value", "named"),
    [
        ("margin", "abc", "safety.margin='abc' is not allowed: expected a finite number"),
        ("margin", -0.001, "safety.margin=-0.001 is not allowed"),
        ("margin", math.nan, "safety.margin=nan is not allowed"),
        ("margin", True, "safety.margin=True is not allowed"),
        ("nudge", None, "safety.nudge=None is not allowed"),
        ("nudge", 0.02, "safety.nudge=0.02 is not allowed: expected a finite number of metres"),
        ("nudge", [0.001], "safety.nudge=[0.001] is not allowed"),
    ],
)
def test_bad_safety_value_is_named(field: str, value: object, named: str) -> None:
    with pytest.raises(ConfigError) as error:
        SafetyConfig(**{field: value})
    assert named in str(error.value)
    assert "[0, 0.01]" in str(error.value)


@pytest.mark.parametrize(
    ("field", "value", "named"),
    [
        ("travel_height", "high", "motor.travel_height='high' is not allowed"),
        ("travel_height", 0.05, "motor.travel_height=0.05 is not allowed"),
        ("travel_height", math.inf, "motor.travel_height=inf is not allowed"),
        ("release_gap", "0.001", "motor.release_gap='0.001' is not allowed"),
        ("release_gap", 0.5, "motor.release_gap=0.5 is not allowed"),
        ("place_yaw", "x", "motor.place_yaw='x' is not allowed"),
        ("place_yaw", 7.0, "motor.place_yaw=7.0 is not allowed: expected a finite number"),
        ("place_yaw", False, "motor.place_yaw=False is not allowed"),
    ],
)
def test_bad_motor_value_is_named(field: str, value: object, named: str) -> None:
    with pytest.raises(ConfigError) as error:
        MotorConfig(**{field: value})
    assert named in str(error.value)


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"rate": "often"}, "faults.rate='often' is not allowed: expected a probability"),
        ({"rate": 1.5}, "faults.rate=1.5 is not allowed"),
        ({"rate": math.nan}, "faults.rate=nan is not allowed"),
        ({"rate": True}, "faults.rate=True is not allowed"),
        ({"kinds": ()}, "faults.kinds=[] is not allowed: expected a non-empty list"),
        ({"kinds": "grasp_slip"}, "faults.kinds='grasp_slip' is not allowed"),
        ({"kinds": ("grasp_slip", "gremlins")}, "faults.kinds='gremlins' is not allowed"),
        ({"kinds": (1,)}, "faults.kinds=1 is not allowed"),
        ({"kinds": ("camera_fail", "camera_fail")}, "expected each kind at most once"),
    ],
)
def test_bad_fault_value_is_named(kwargs: dict, named: str) -> None:
    with pytest.raises(ConfigError) as error:
        FaultConfig(**kwargs)
    assert named in str(error.value)


def test_good_values_are_kept() -> None:
    assert SafetyConfig(margin=0, nudge=0.01) == SafetyConfig(margin=0.0, nudge=0.01)
    assert MotorConfig(travel_height=0.1, release_gap=0.0, place_yaw=-math.pi).place_yaw == -math.pi
    faults = FaultConfig(rate=1, kinds=["camera_fail"])  # a list, as a config file gives
    assert faults.kinds == ("camera_fail",) and hash(faults) == hash(
        FaultConfig(rate=1, kinds=("camera_fail",))
    )
    assert FaultConfig().kinds == FAULT_KINDS


def _play(*args: str) -> entry.Done:
    """jaxcur-play in this process (`tests.entry`)."""
    return entry.run("play", *args, cwd=ROOT)


def test_play_names_a_bad_safety_value_before_any_work(tmp_path: Path) -> None:
    done = _play("safety.margin=0.5", f"hydra.run.dir={tmp_path}")
    output = done.stdout + done.stderr
    assert done.returncode == 2, output
    assert "safety.margin=0.5 is not allowed" in output
    assert "Traceback" not in output
    assert not (tmp_path / "interactions.parquet").exists()


@pytest.mark.parametrize(
    ("override", "named"),
    [("safety.margin=abc", "full_key: safety.margin"), ("motor.hight=1", "Key 'hight'")],
)
def test_play_refuses_a_wrong_type_or_key_at_compose(
    tmp_path: Path, override: str, named: str
) -> None:
    done = _play(override, f"hydra.run.dir={tmp_path}")
    output = done.stdout + done.stderr
    assert done.returncode == 1, output
    assert named in output
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("override", "named"),
    [
        (
            "method=true_progress",
            "method='true_progress' is not allowed on a robot: it is an oracle",
        ),
        ("method=curiousity", "method='curiousity' is not allowed: expected a registered signal"),
        ("plugins=[no_such_module]", "plugins: cannot import 'no_such_module'"),
    ],
)
def test_play_refuses_a_method_it_cannot_run_before_any_work(
    tmp_path: Path, override: str, named: str
) -> None:
    done = _play(override, f"hydra.run.dir={tmp_path}")
    output = done.stdout + done.stderr
    assert done.returncode == 2, output
    assert named in output and "Traceback" not in output
    if "true_progress" in override:
        assert "a robot does not have" in output
    if "curiousity" in override:
        assert "'error_reduction'" in output  # the registered signals are listed
    assert not any(tmp_path.iterdir())
