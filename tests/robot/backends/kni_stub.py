"""A stub `libkni_wrapper.so` for the Katana tests, built with gcc from C written to the
declarations of KNI 4.3's kni_wrapper (see `jaxcur.robot.backends.kni`).

It behaves like the real library where the adapter relies on it, failure modes included,
picked by the environment variable `KNI_STUB_MODE` (read in `initKatana`, so a worker
process inherits it), a comma-separated list of:

- `refuse`: `initKatana` prints an error and calls `exit(1)`, as KNI does when nothing
  answers at the Katana's address;
- `wrong_type`: `initKatana` calls `exit(0)`, as `CKatana::create` does for a config file
  of another Katana type;
- `silent_peer`: `initKatana` blocks in `read()` forever (a peer that accepts and never
  answers);
- `hang_read`: `getPosition` blocks in `read()` forever;
- `hang_move`: the moves block forever; `no_move`: they return success without moving;
- `no_gripper`: the gripper calls succeed and the gripper never moves (`isPresent: NO`);
- `fail_psi_above=X`: moveToPos returns -1 (no IK solution) when psi > X.

`KNI_STUB_BLOCK=N` makes a closing gripper stop at encoder N (a block between the fingers)
from the second `closeGripper` on (the first is `connect()`'s check of the empty gripper);
`KNI_STUB_CLOSED=N` and `KNI_STUB_OPEN=N` set the gripper's real closed and open encoders.
In-process tests also read the stub's state through its `stub_*` hooks.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

SOURCE = r"""
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

struct TPos { double X, Y, Z; double phi, theta, psi; };

static int next_status = 1, last_velocity, last_acceleration, last_axis, motors_on = 0;
static int gripper = 20000, gripper_target = 20000, gripper_open = 30770, gripper_closed = 12240;
static int block_at = 0, collision_detection = 0, position_limit = 0, velocity_limit = 0;
static int unblocked = 0, closes = 0;
static double fail_psi_above = 100.0;
static char last_call[32], mode[256];
static char *kept_config, *kept_ip;  /* KNI keeps the char* it is given */
static struct TPos last_pos, current = {100.0, 200.0, 300.0, 0.25, 3.0, -0.5};

static int has(const char *m) { return strstr(mode, m) != NULL; }
static void block_forever(void) {
    int fds[2]; char c;
    if (pipe(fds) == 0) for (;;) if (read(fds[0], &c, 1) < 0) break;
    for (;;) pause();
}
static int env_int(const char *name, int fallback) {
    const char *v = getenv(name);
    return v ? atoi(v) : fallback;
}
static int done(const char *name) {
    int status = next_status;
    strncpy(last_call, name, sizeof last_call - 1);
    next_status = 1;
    return status;
}
int initKatana(char *configFile, char *ipaddress) {
    const char *m = getenv("KNI_STUB_MODE"), *f;
    if (m) { strncpy(mode, m, sizeof mode - 1); }
    f = strstr(mode, "fail_psi_above=");
    if (f) fail_psi_above = atof(f + strlen("fail_psi_above="));
    block_at = env_int("KNI_STUB_BLOCK", block_at);
    gripper_closed = env_int("KNI_STUB_CLOSED", gripper_closed);
    gripper_open = env_int("KNI_STUB_OPEN", gripper_open);
    kept_config = configFile; kept_ip = ipaddress;
    if (has("refuse")) {
        printf("ERROR: connection to %s:5566 refused\n", ipaddress);
        exit(1);
    }
    if (has("wrong_type")) { printf("Exit: Incompatible Config File!\n"); exit(0); }
    if (has("silent_peer")) block_forever();
    return done("initKatana");
}
int calibrate(int axis) { last_axis = axis; motors_on = 1; return done("calibrate"); }
int allMotorsOn(void) { motors_on = 1; return done("allMotorsOn"); }
int allMotorsOff(void) { motors_on = 0; return done("allMotorsOff"); }
int openGripper(void) {
    if (!has("no_gripper")) gripper_target = gripper_open;
    return done("openGripper");
}
int closeGripper(void) {
    closes += 1;
    if (!has("no_gripper"))
        gripper_target = block_at && closes > 1 ? block_at : gripper_closed;
    return done("closeGripper");
}
static int move(const char *name, struct TPos *pos, int velocity, int acceleration) {
    last_pos = *pos;
    last_velocity = velocity; last_acceleration = acceleration;
    if (has("hang_move")) block_forever();
    if (strcmp(name, "moveToPos") == 0 && pos->psi > fail_psi_above) {
        done(name);
        return -1;
    }
    if (!has("no_move")) current = *pos;
    return done(name);
}
int moveToPos(struct TPos *pos, int velocity, int acceleration) {
    return move("moveToPos", pos, velocity, acceleration);
}
int moveToPosLin(struct TPos *targetPos, int velocity, int acceleration) {
    return move("moveToPosLin", targetPos, velocity, acceleration);
}
int getPosition(struct TPos *pos) {
    if (has("hang_read")) block_forever();
    *pos = current;
    return done("getPosition");
}
int getEncoder(int axis, int *value) {
    last_axis = axis;
    if (axis == 6) {
        int delta = gripper_target - gripper;
        gripper += delta > 4000 ? 4000 : (delta < -4000 ? -4000 : delta);
        *value = gripper;
    } else {
        *value = 1000 * axis;
    }
    return done("getEncoder");
}
int getNumberOfMotors(void) { return 6; }
int unblock(void) { unblocked += 1; return done("unblock"); }
int setCollisionDetection(int axis, bool state) {
    collision_detection = state; return done("setCollisionDetection");
}
int setPositionCollisionLimit(int axis, int limit) {
    position_limit = limit; return done("setPositionCollisionLimit");
}
int setVelocityCollisionLimit(int axis, int limit) {
    velocity_limit = limit; return done("setVelocityCollisionLimit");
}

/* test hooks, for tests that load the stub in their own process */
void stub_set_status(int status) { next_status = status; }
void stub_set_block(int value) { block_at = value; }
void stub_set_mode(const char *m) { strncpy(mode, m, sizeof mode - 1); }
double stub_last_field(int i) {
    switch (i) {
        case 0: return last_pos.X;
        case 1: return last_pos.Y;
        case 2: return last_pos.Z;
        case 3: return last_pos.phi;
        case 4: return last_pos.theta;
        default: return last_pos.psi;
    }
}
int stub_last_velocity(void) { return last_velocity; }
int stub_last_acceleration(void) { return last_acceleration; }
int stub_last_axis(void) { return last_axis; }
int stub_motors_on(void) { return motors_on; }
int stub_collision(int i) {
    return i == 0 ? collision_detection : (i == 1 ? position_limit : velocity_limit);
}
int stub_unblocked(void) { return unblocked; }
const char *stub_last_call(void) { return last_call; }
const char *stub_kept_config(void) { return kept_config; }
const char *stub_kept_ip(void) { return kept_ip; }
"""


def compile_c(directory: Path, name: str, source: str) -> str:
    """Builds `source` into `directory/lib<name>.so` with gcc; returns its path."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail("gcc is needed to build the stub KNI library for the ctypes tests")
    c_file, so_file = directory / f"{name}.c", directory / f"lib{name}.so"
    c_file.write_text(source)
    subprocess.run(
        [gcc, "-shared", "-fPIC", "-O0", "-Wall", "-o", str(so_file), str(c_file)],
        check=True,
        capture_output=True,
    )
    return str(so_file)


def build(directory: Path) -> str:
    """The stub library, built into `directory`."""
    return compile_c(directory, "kni_stub", SOURCE)


def build_partial(directory: Path) -> str:
    """The stub with `getNumberOfMotors` calling `kni_base_motors`, which no linked object
    defines, as KNI's own `lib/linux/kni.so` leaves its base objects out; built into
    `directory`."""
    source = SOURCE.replace(
        "int getNumberOfMotors(void) { return 6; }",
        "extern int kni_base_motors(void);\n"
        "int getNumberOfMotors(void) { return kni_base_motors(); }",
    )
    assert source != SOURCE
    return compile_c(directory, "kni_partial", source)
