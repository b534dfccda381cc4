"""KNI in a watched worker process (issue case 1 and the others, end to end): the stub
library of tests/robot/backends/kni_stub.py reproduces the real library's failure modes, and the
adapter drives it through `KNIProcess` as it drives a real Katana."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import time

import pytest

from jaxcur.robot.backends.katana import KatanaArm, KatanaConfig, KNIProcess, KNITimeouts
from jaxcur.robot.seams import ArmError
from tests.robot.backends import kni_stub

FAST = KNITimeouts(connect=4.0, calibrate=4.0, move=4.0, read=3.0, command=4.0)  # CI: loaded


@pytest.fixture(scope="module")
def stub_path(tmp_path_factory):
    return kni_stub.build(tmp_path_factory.mktemp("kni_worker"))


def _arm(stub_path: str, monkeypatch, mode: str = "", **changes) -> KatanaArm:
    monkeypatch.setenv("KNI_STUB_MODE", mode)
    config = dataclasses.replace(KatanaConfig(library=stub_path, timeouts=FAST), **changes)
    return KatanaArm(config, sleep=lambda s: None)


def test_the_worker_runs_a_session(stub_path, monkeypatch):
    monkeypatch.setenv("KNI_STUB_BLOCK", "20000")
    arm = _arm(stub_path, monkeypatch, velocity=77)
    assert isinstance(arm.kni, KNIProcess)
    assert arm.kni.pid != os.getpid() and arm.kni.alive()
    with arm:
        arm.reach(0.1, -0.05, 0.08, 0.7)
        assert arm.position() == pytest.approx((0.1, -0.05, 0.08, 0.7))
        arm.move_down(0.02)
        assert arm.grasp() is True  # the fingers stopped on the block, at 20000
        arm.move_up(0.08)
        arm.release()
    assert not arm.kni.alive()  # closing ends the worker


def test_a_refused_connection_is_an_arm_error_not_an_exit(stub_path, monkeypatch):
    arm = _arm(stub_path, monkeypatch, "refuse", ip_address="10.9.8.7")
    with pytest.raises(ArmError) as err:
        arm.connect()
    message = str(err.value)
    assert "exited with code 1 during initKatana" in message
    assert "KNI printed: ERROR: connection to 10.9.8.7:5566 refused" in message
    assert os.getpid() > 0  # this process lives on


def test_a_config_for_another_katana_type_is_an_arm_error(stub_path, monkeypatch):
    arm = _arm(stub_path, monkeypatch, "wrong_type")
    with pytest.raises(ArmError, match=r"exited with code 0 during initKatana.*Incompatible"):
        arm.connect()


def test_a_peer_that_never_answers_times_out(stub_path, monkeypatch):
    arm = _arm(stub_path, monkeypatch, "silent_peer")
    started = time.perf_counter()
    with pytest.raises(ArmError, match=r"initKatana did not return within 4 s .*connect"):
        arm.connect()
    assert time.perf_counter() - started < 30
    assert not arm.kni.alive()  # the frozen worker was killed


def test_a_read_that_never_returns_times_out_and_later_calls_fail_fast(stub_path, monkeypatch):
    arm = _arm(stub_path, monkeypatch, "hang_read")
    with pytest.raises(ArmError, match=r"getPosition did not return within 3 s .*read.*motors on"):
        arm.connect()  # connect ends by reading the pose
    with pytest.raises(ArmError, match="the KNI worker has stopped"):
        arm.kni.call("getNumberOfMotors")


def test_a_move_that_never_returns_times_out(stub_path, monkeypatch):
    arm = _arm(stub_path, monkeypatch, "hang_move")
    arm.connect()
    with pytest.raises(ArmError, match=r"moveToPos did not return within 4 s .*move"):
        arm.reach(0.1, 0.0, 0.1, 0.0)


def test_a_move_that_reports_success_without_moving(stub_path, monkeypatch):
    arm = _arm(stub_path, monkeypatch, "no_move")
    arm.connect()
    with pytest.raises(ArmError, match=r"moveToPos to .* returned success, but the arm reads"):
        arm.reach(0.1, 0.0, 0.1, 0.0)


def test_a_gripper_that_never_moves(stub_path, monkeypatch):
    arm = _arm(stub_path, monkeypatch, "no_gripper")
    with pytest.raises(ArmError, match=r"did not move on closeGripper.*isPresent: NO"):
        arm.connect()


def test_the_katana_300s_gripper_encoders_are_refused_with_the_6m180s(stub_path, monkeypatch):
    monkeypatch.setenv("KNI_STUB_OPEN", "31000")
    monkeypatch.setenv("KNI_STUB_CLOSED", "-16768")
    with pytest.raises(ArmError, match="closed to -16768"):
        _arm(stub_path, monkeypatch).connect()
    arm = _arm(stub_path, monkeypatch, gripper_open_encoder=31000, gripper_closed_encoder=-16768)
    arm.connect()
    arm.reach(0.1, 0.0, 0.05, 0.0)
    assert arm.grasp() is False  # empty: the fingers closed fully
    arm.close()


def test_the_ptp_retry_at_yaw_plus_pi_through_the_worker(stub_path, monkeypatch):
    arm = _arm(stub_path, monkeypatch, "fail_psi_above=0.0")
    arm.connect()
    arm.reach(0.1, 0.05, 0.1, 0.2)  # psi > 0 at yaw 0.2 here; yaw + pi gives psi < 0
    *_, yaw = arm.position()
    assert abs(math.remainder(yaw - 0.2, 2 * math.pi)) == pytest.approx(math.pi)
    arm.close()


def test_a_missing_library_is_named_by_the_worker(tmp_path, monkeypatch):
    missing = tmp_path / "libkni_wrapper.so"
    with pytest.raises(ArmError, match=f"cannot load the KNI library '{missing}'"):
        _arm(str(missing), monkeypatch)


def _check(library: str):
    return subprocess.run(
        [sys.executable, "-m", "jaxcur.robot.backends.kni", "--check", library],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_the_library_check_passes_a_whole_wrapper(stub_path):
    done = _check(stub_path)
    assert done.returncode == 0, done.stderr
    assert "loads and defines the 15 functions" in done.stdout


def test_the_library_check_names_a_symbol_no_linked_object_defines(tmp_path):
    """As KNI's own `lib/linux/kni.so` does: the wrapper without KNI's base objects."""
    done = _check(kni_stub.build_partial(tmp_path))
    assert done.returncode == 1
    assert "not usable" in done.stderr and "undefined symbol: kni_base_motors" in done.stderr
