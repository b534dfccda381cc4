"""The curious play loop: the paper's 12-step procedure (§III-B) on a robot.

One interaction: (1) snapshot, (2) perception, (3) memory update, (4) the value system ranks
the available (state, action) pairs, (5) attention finds a placement point for the best pair
the scene admits, (6) a block outside that field is picked at random, (7) the motor
primitives move it, (8) the predictor predicts, (9–10) the outcome is perceived and
inferred, (11) the predictor, transition model and values are updated. The agent is the
batch engine's (`jaxcur.agent.make_agent`), one agent, unbatched, each function jitted once.

After every interaction one row is appended to `interactions.parquet` and the learner, the
world model and (on the stand-in) the physics state are checkpointed atomically to
`checkpoint.npz` (arrays and JSON text; loaded without pickle). Every random draw of an
interaction comes from (seed, interaction), so a resumed run repeats exactly what the
uninterrupted run would have done.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import cv2
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pandas as pd

from jaxcur import numerics, signals, store
from jaxcur.agent import AgentState, make_agent, tables
from jaxcur.config import N_ACTIONS, AgentConfig, ConfigError, agent_params, check_alpha
from jaxcur.results import read_parquet
from jaxcur.robot import attention, memory, motor, perception
from jaxcur.robot.calibration import Calibration
from jaxcur.robot.faults import FaultConfig, FaultInjector
from jaxcur.robot.memory import Inference, Target, WorldModel
from jaxcur.robot.motor import MotorConfig
from jaxcur.robot.overlay import draw_overlay
from jaxcur.robot.safety import SafetyConfig, SafetyMonitor
from jaxcur.robot.seams import Arm, Camera, CameraError
from jaxcur.robot.sim import BLOCK_SIZE, Sim

LOG_NAME = "interactions.parquet"
CHECKPOINT_NAME = "checkpoint.npz"
CALIBRATION_NAME = "calibration.json"
GROWS_ON_RESUME = ("interactions",)  # the one key a resumed run may change
DTYPE = "float32"  # the play agent's (make_agent's default)
START_STREAM = 2**32 - 1  # the random stream of the start-up snapshot (interactions use k)


@dataclasses.dataclass(frozen=True)
class PlayConfig:
    """One play run (paper §IV-B: four blocks, towers of at most three)."""

    interactions: int = 150
    seed: int = 0
    method: str = "curiosity"  # any registered signal but an oracle (`jaxcur.signals`)
    plugins: tuple[str, ...] = ()  # modules imported first: they register signals of their own
    agent: AgentConfig = dataclasses.field(default_factory=AgentConfig)
    max_height: int = 3
    retries: int = 3  # re-perceive / re-grasp attempts before a clean stop
    play_area: tuple[float, float] = (0.14, 0.1)  # |x|, |y| limits of floor placements, m
    motor: MotorConfig = dataclasses.field(default_factory=MotorConfig)
    safety: SafetyConfig = dataclasses.field(default_factory=SafetyConfig)
    perception: perception.PerceptionConfig = dataclasses.field(
        default_factory=perception.PerceptionConfig
    )
    faults: FaultConfig = dataclasses.field(default_factory=FaultConfig)

    def __post_init__(self) -> None:
        for key, minimum in (("interactions", 1), ("seed", 0), ("retries", 0)):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ConfigError(f"{key}={value!r}: expected an integer >= {minimum}")
        signals.load(self.plugins)
        if signals.get(self.method).oracle:
            raise ConfigError(
                f"method={self.method!r} is not allowed on a robot: it is an oracle that "
                "reads the true model u of the simulated world, which a robot does not have; "
                "run it in simulation (fig5.py, sweep.py, bench.py)"
            )
        check_alpha(self.agent.alpha, DTYPE)
        if self.max_height != 3:
            raise ConfigError(
                f"max_height={self.max_height!r}: the stand-in's four blocks and the paper "
                "(§IV-B) limit towers to 3"
            )


class PlayStoppedError(RuntimeError):
    """The loop stopped cleanly (state saved) because a fault could not be handled."""


@dataclasses.dataclass
class Rig:
    """The robot the loop drives: the seams, the calibration, and sim-only extras."""

    camera: Camera
    arm: Arm
    calibration: Calibration
    colours: tuple[str, ...]
    sim: Sim | None = None
    injector: FaultInjector | None = None
    # the teacher puts a block back on the floor at (x, y): a human at a real rig; on the
    # stand-in, `Sim.set_block`. None: the loop stops and asks for it instead.
    teacher: Callable[[str, float, float], None] | None = None
    # the world-side teacher's tidying after a placement settles (blocks left leaning or
    # thrown out of the play area are laid flat on free floor); returns its interventions
    tidy: Callable[[], list[dict]] | None = None

    def reseed(self, seed: int, step: int) -> None:
        """Gives the stand-in's noise sources the interaction's own streams."""
        for i, part in enumerate((self.camera, self.arm)):
            if hasattr(part, "rng"):
                part.rng = np.random.default_rng([seed, step, 1 + i])

    def physics_state(self) -> np.ndarray:
        """The stand-in's full physics state (empty on real hardware)."""
        if self.sim is None:
            return np.zeros(0)
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.sim.model, spec))
        mujoco.mj_getState(self.sim.model, self.sim.data, state, spec)
        return state

    def restore_physics(self, state: np.ndarray) -> None:
        """Puts the stand-in back into a saved physics state."""
        if self.sim is not None and state.size:
            spec = mujoco.mjtState.mjSTATE_INTEGRATION
            mujoco.mj_setState(self.sim.model, self.sim.data, state, spec)
            mujoco.mj_forward(self.sim.model, self.sim.data)


def rank_pairs(
    q: np.ndarray, available: np.ndarray, chosen: tuple[int, int], rng: np.random.Generator
) -> list[tuple[int, int]]:
    """The available pairs, the agent's choice first, then by Q (ties in random order)."""
    pairs = [(int(s), int(a)) for s, a in zip(*np.nonzero(available), strict=True)]
    jitter = rng.permutation(len(pairs))
    order = sorted(range(len(pairs)), key=lambda i: (-float(q[pairs[i]]), jitter[i]))
    ranked = [pairs[i] for i in order]
    ranked.remove(chosen)
    return [chosen, *ranked]


class Player:
    """Runs play on a rig and keeps the run directory: log, checkpoint, frames, video."""

    def __init__(
        self,
        config: PlayConfig,
        rig: Rig,
        run_dir: str | Path,
        on_frame: Callable[[np.ndarray], None] | None = None,
    ) -> None:
        self.config, self.rig, self.run_dir = config, rig, Path(run_dir)
        self.on_frame = on_frame
        self.n_states = config.max_height + 1
        agent = make_agent(config.max_height, config.agent, config.method, DTYPE)
        self.params = agent_params(config.agent, DTYPE)
        self._init = agent.init
        self._act = jax.jit(agent.act)
        self._observe = jax.jit(agent.observe)
        self._tables = jax.jit(lambda state: tables(state, agent.reward))
        self.safety = SafetyMonitor(rig.arm.workspace, config.safety, config.motor)
        self.rows: list[dict] = []
        self.step = 0
        self.agent_state: AgentState | None = None
        self.model: WorldModel | None = None
        self._floor = self._floor_mask()
        self._scene_of: WorldModel | None = None
        self._surfaces_cache: list[attention.Surface] = []
        self._scene_cache: attention.Scene | None = None
        self.writer: store.Run | None = None  # set by `start`

    # ----- the run -----------------------------------------------------------------------
    def load(self) -> None:
        """Reads the run directory's checkpoint and log (writes nothing), to resume from.

        Raises:
          store.CorruptRunError: the checkpoint is missing or unreadable, naming it.
          store.RunRefusedError: it holds more interactions than `config.interactions`.
        """
        path = self.run_dir / CHECKPOINT_NAME
        try:
            self._load(path)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as error:
            raise store.CorruptRunError(
                f"{path} cannot be read ({type(error).__name__}: {error}); the log "
                f"{self.run_dir / LOG_NAME} is left as it is"
            ) from None
        if self.step > self.config.interactions:
            raise store.RunRefusedError(
                f"{self.run_dir} holds {self.step} interactions, more than "
                f"interactions={self.config.interactions}: ask for at least {self.step}"
            )

    def start(self, writer: store.Run) -> None:
        """Writes through `writer` from now on; a fresh run (nothing `load`ed) perceives the
        initial layout and saves it."""
        self.writer = writer
        if self.agent_state is not None:
            return
        self.agent_state = self._init(self.params)
        self.rig.reseed(self.config.seed, START_STREAM)
        _, detections = self._perceive([])
        self.model = memory.initial_model(detections, self.rig.calibration, self.rig.colours)
        self._save()

    def run(self, progress: Callable[[int, dict], None] | None = None) -> list[dict]:
        """Plays until `config.interactions` interactions are logged."""
        while self.step < self.config.interactions:
            row = self.interact()
            if progress is not None:
                progress(self.step, row)
        return self.rows

    def interact(self) -> dict:
        """One interaction of §III-B; appends its row and checkpoints."""
        cfg, k = self.config, self.step
        started = time.perf_counter()
        rng = np.random.default_rng([cfg.seed, k])
        self.rig.reseed(cfg.seed, k)
        faults: list[dict] = []
        interventions: list[dict] = []
        injected = None
        if self.rig.injector is not None:
            injected = self.rig.injector.inject(np.random.default_rng([cfg.seed, k, 3]))
        host = _Clock()
        frame, model = self._look(self.model, faults, host)  # steps 1-3
        if self._return_strays(model, interventions):
            frame, model = self._look(model, faults, host)
        with host:  # step 4: the value system ranks the pairs the scene admits (§III-A)
            available = self._available(model)
            noise = jax.random.uniform(
                jax.random.fold_in(jax.random.key(cfg.seed), k), (self.n_states * N_ACTIONS,)
            )
            agent_state, decision = self._act(
                noise, self.agent_state, jnp.asarray(available), self.params
            )
            if not np.isfinite(np.asarray(decision.reward)).all():
                numerics.check_reward(f"play {cfg.method}", np.array([k + 1]), [cfg.seed])
            chosen = (int(decision.state), int(decision.action))
            ranked = rank_pairs(np.asarray(decision.q), available, chosen, rng)
            planned = self._tables(agent_state)
            progress = np.asarray(planned.learning_progress)
        with host:  # steps 5-6: attention, the block to pick, the safety monitor
            choice, jammed = self._choose(model, ranked, rng, interventions)
        if jammed and self._clear_jam(model, jammed, rng, interventions):
            frame, model = self._look(model, faults, host)
            with host:
                choice, _ = self._choose(model, ranked, rng, interventions)
        if choice is None:
            raise self._stop("no placement the scene admits passed the safety monitor")
        placement, target, picked, pick_verdict, place_verdict = choice
        s, a = placement.state, placement.action
        prediction = float(np.asarray(planned.p_stable)[s, a])  # step 8
        overlay = draw_overlay(
            frame,
            list(self._last_detections.values()),
            placement,
            self._surfaces(model),
            label=f"{k}: place {picked} s={s} a={a} P(stable)={prediction:.2f}",
        )
        self._emit(overlay)
        model = self._pick(model, picked, pick_verdict, faults)  # step 7
        motor.place(
            self.rig.arm,
            place_verdict.x,
            place_verdict.y,
            s * BLOCK_SIZE,
            place_verdict.yaw,
            cfg.motor,
        )
        if self.rig.tidy is not None:
            interventions.extend(self.rig.tidy())
        frame, new_model, inference = self._outcome(model, picked, target, faults, host)
        stable = inference.stable
        agent_state = self._observe(  # steps 10-11
            agent_state,
            jnp.int32(s),
            jnp.int32(a),
            jnp.bool_(stable),
            jnp.int32(inference.next_state),
            self.params,
        )
        self._check_numerics(agent_state, k + 1)
        after = self._tables(agent_state)
        self._emit(
            draw_overlay(
                frame,
                list(self._last_detections.values()),
                label=(f"{k}: {'stable' if stable else 'falling'} -> s'={inference.next_state}"),
            )
        )
        row = self._row(
            k,
            placement,
            target,
            picked,
            prediction,
            inference,
            progress,
            np.asarray(after.p_stable),
            interventions,
            faults,
            injected,
        )
        row["host_ms"] = host.ms
        row["wall_s"] = time.perf_counter() - started
        self.agent_state, self.model = agent_state, new_model
        self.rows.append(row)
        self.step = k + 1
        self._save()
        return row

    # ----- steps ---------------------------------------------------------------------------
    def _perceive(self, faults: list[dict], host: _Clock | None = None) -> tuple[np.ndarray, dict]:
        """Steps 1-2, retrying a failed frame; `host` times perception (not the camera)."""
        for attempt in range(self.config.retries + 1):
            try:
                frame = self.rig.camera.snapshot()
            except CameraError as error:
                faults.append(
                    {
                        "kind": "camera_fail",
                        "handling": "retry",
                        "attempt": attempt,
                        "error": str(error),
                    }
                )
                continue
            with host or _Clock():
                detections = perception.detect(frame, self.config.perception)
            if self.rig.injector is not None:
                detections = self.rig.injector.filter(detections)
            self._last_detections = detections
            return frame, detections
        raise self._stop("the camera gave no frame", faults)

    def _look(self, model: WorldModel, faults: list[dict], host: _Clock | None = None):
        """Steps 1-3 before acting: re-perceive while a block is missing."""
        host = host or _Clock()
        for attempt in range(self.config.retries + 1):
            frame, detections = self._perceive(faults, host)
            with host:
                new, inference = memory.refresh(model, detections, self.rig.calibration)
            if not inference.missing:
                break
            faults.append(
                {
                    "kind": "perception_miss",
                    "handling": "re-perceive",
                    "blocks": list(inference.missing),
                    "attempt": attempt,
                }
            )
        else:
            raise self._stop(f"blocks {list(inference.missing)} stay unseen", faults)
        if inference.moved:
            faults.append(
                {"kind": "block_moved", "handling": "re-localised", "blocks": list(inference.moved)}
            )
        return frame, new

    def _outcome(self, model, picked, target, faults, host):
        """Steps 9-10: perceive and infer the outcome; re-perceive while a block is missing."""
        for attempt in range(self.config.retries + 1):
            frame, detections = self._perceive(faults, host)
            with host:
                new, inference = memory.update(
                    model, picked, target, detections, self.rig.calibration
                )
            if not inference.missing:
                return frame, new, inference
            faults.append(
                {
                    "kind": "perception_miss",
                    "handling": "re-perceive",
                    "blocks": list(inference.missing),
                    "attempt": attempt,
                }
            )
        raise self._stop(f"after placing, blocks {list(inference.missing)} stay unseen", faults)

    def _surfaces(self, model: WorldModel) -> list[attention.Surface]:
        """The stacks as attention sees them, computed once per world model."""
        self._cache(model)
        return self._surfaces_cache

    def _scene(self, model: WorldModel) -> attention.Scene:
        """Attention's maps of the scene (for its pairs and its search), once per model."""
        self._cache(model)
        return self._scene_cache

    def _cache(self, model: WorldModel) -> None:
        if self._scene_of is not model:
            self._surfaces_cache = memory.surfaces(model, self.rig.calibration)
            self._scene_cache = attention.Scene(self._surfaces_cache, self._floor)
            self._scene_of = model

    def _available(self, model: WorldModel) -> np.ndarray:
        """The available transitions: every (state, action) the attention module finds
        somewhere in the scene ("maps the current situation to a set of the possible
        transitions", §III-A), so the agent never wants a pair the blocks cannot give."""
        available = np.zeros((self.n_states, N_ACTIONS), dtype=bool)
        for s, a in self._scene(model).admitted_pairs():
            if s < self.config.max_height:
                available[s, a] = True
        if not available.any():
            raise self._stop("the scene admits no placement (no free floor in the play area)")
        return available

    def _choose(self, model, ranked, rng, interventions):
        """Steps 5-6: the best admitted pair whose pick and place pass the monitor.

        Returns (choice or None, jammed). `jammed` lists the blocks whose picks were vetoed
        for clearance when the agent's own choice (`ranked[0]`) had a placement but no
        block could be picked for it; when no pair passes at all, every block whose pick
        was vetoed; empty otherwise. The placement's `rank` is its index in `ranked`.
        """
        scene = self._scene(model)
        start, jammed, every = 0, [], []
        while start < len(ranked):
            found = scene.search(ranked[start:])
            if found is None:
                break
            placement = dataclasses.replace(found, rank=start + found.rank)
            start = placement.rank + 1
            s = placement.state
            x, y = self.rig.calibration.pixel_to_table(
                np.asarray(placement.point, dtype=float), s * BLOCK_SIZE
            )
            below = _stack_under(model, self.rig, placement.point, s)
            target = Target(float(x), float(y), s, below)
            vetoed = []
            for picked in self._pick_candidates(model, placement, below, rng):
                pick_verdict = self.safety.check_pick(model, picked)
                interventions.extend(pick_verdict.interventions)
                if not pick_verdict.allowed:
                    vetoed.append(picked)
                    every.append(picked)
                    continue
                place_verdict = self.safety.check_place(model, target.x, target.y, s, picked)
                interventions.extend(place_verdict.interventions)
                if place_verdict.allowed:
                    return (placement, target, picked, pick_verdict, place_verdict), jammed
                vetoed = []  # the place is vetoed whichever block is carried: no jam
                break
            if placement.rank == 0:
                jammed = vetoed
        return None, jammed or every

    def _return_strays(self, model: WorldModel, interventions: list[dict]) -> bool:
        """The teacher's job: blocks that fell out of the play area go back to free floor."""
        ax, ay = self.config.play_area
        margin = 0.03
        strays = [
            c
            for c in model.tops()
            if abs(model.blocks[c].x) > ax + margin or abs(model.blocks[c].y) > ay + margin
        ]
        for colour in strays:
            if self.rig.teacher is None:
                raise self._stop(f"block {colour} left the play area; put it back on the table")
            spot = self._teacher_put(model, colour, "teacher_return", interventions)
            if spot is None:
                raise self._stop(f"block {colour} left the play area and there is no free floor")
            moved = dataclasses.replace(model.blocks[colour], x=spot[0], y=spot[1])
            model = dataclasses.replace(model, blocks={**model.blocks, colour: moved})
        return bool(strays)

    def _clear_jam(
        self, model: WorldModel, jammed: list[str], rng, interventions: list[dict]
    ) -> bool:
        """The teacher's nudge (the paper's teacher moved blocks the arm could not grasp):
        when the agent's choice has a placement but every block it could pick is jammed
        against a neighbour, one of those blocks is put on free floor. False when there is
        no teacher (the choice then falls through to the next-ranked pair)."""
        if self.rig.teacher is None or not jammed:
            return False
        vetoed = sorted(set(jammed))
        colour = vetoed[int(rng.integers(len(vetoed)))]
        return self._teacher_put(model, colour, "teacher_nudge", interventions) is not None

    def _teacher_put(
        self, model: WorldModel, colour: str, kind: str, interventions: list[dict]
    ) -> tuple[float, float] | None:
        """Has the teacher put `colour` on the free floor spot attention finds first (a
        (0, 0) placement); logs it. None, and nothing moved, if there is no free floor."""
        spot = self._scene(model).search([(0, 0)])
        if spot is None:
            return None
        x, y = (
            float(v)
            for v in self.rig.calibration.pixel_to_table(np.asarray(spot.point, float), 0.0)
        )
        self.rig.teacher(colour, x, y)
        interventions.append({"kind": kind, "block": colour, "to": [round(x, 4), round(y, 4)]})
        return x, y

    def _pick_candidates(self, model, placement, below, rng) -> list[str]:
        """Top blocks outside the placement's field and not of the target stack, shuffled."""
        target_stack = model.stack_of(below) if below is not None else []
        u, v = placement.point
        half = attention.FIELD // 2 + attention.SHIFT
        candidates = []
        for colour in model.tops():
            if colour in target_stack:
                continue
            block = model.blocks[colour]
            mask = memory.footprint(block, block.top_z, self.rig.calibration)
            if mask[max(v - half, 0) : v + half, max(u - half, 0) : u + half].any():
                continue  # it shows in the field: moving it would change (s, a)
            candidates.append(colour)
        return [candidates[i] for i in rng.permutation(len(candidates))]

    def _pick(self, model: WorldModel, picked: str, verdict, faults) -> WorldModel:
        """Step 7's pick, retried after a slip. After two misses at the believed height it
        probes the floor: a block memory believes stacked may have come down unseen, and a
        grasp there corrects the model. Returns the (possibly corrected) model."""
        block = model.blocks[picked]
        heights = [block.height] * min(2, self.config.retries + 1)
        heights += [1] * (self.config.retries + 1 - len(heights))
        for attempt, height in enumerate(heights):
            top_z = height * BLOCK_SIZE
            if motor.pick(
                self.rig.arm, verdict.x, verdict.y, top_z, verdict.yaw, self.config.motor
            ):
                if height == block.height:
                    return model
                faults.append(
                    {
                        "kind": "height_belief",
                        "handling": "corrected by grasp",
                        "block": picked,
                        "believed": block.height,
                        "found": height,
                    }
                )
                fixed = dataclasses.replace(block, height=height, below=None)
                return dataclasses.replace(model, blocks={**model.blocks, picked: fixed})
            faults.append(
                {"kind": "grasp_slip", "handling": "retry", "block": picked, "attempt": attempt}
            )
        self.rig.arm.move_out_of_view()
        raise self._stop(f"could not grasp {picked}", faults)

    # ----- bookkeeping -------------------------------------------------------------------
    def _floor_mask(self) -> np.ndarray:
        """Pixels where a floor placement may be centred: the play area on the table."""
        ax, ay = self.config.play_area
        corners = np.array([[-ax, -ay, 0.0], [ax, -ay, 0.0], [ax, ay, 0.0], [-ax, ay, 0.0]])
        uv = self.rig.calibration.table_to_pixel(corners)
        mask = np.zeros(attention.IMAGE_HW, dtype=np.uint8)
        cv2.fillConvexPoly(mask, np.rint(uv).astype(np.int32), 1)
        return mask.astype(bool)

    def _emit(self, frame: np.ndarray) -> None:
        if self.on_frame is not None:
            self.on_frame(frame)

    def _stop(self, why: str, faults: list[dict] | None = None) -> PlayStoppedError:
        self._save()
        detail = f"; faults: {json.dumps(faults)}" if faults else ""
        return PlayStoppedError(
            f"interaction {self.step}: {why}. The state is saved; fix the scene and rerun "
            f"with resume=true{detail}"
        )

    def _row(
        self,
        k,
        placement,
        target,
        picked,
        prediction,
        inference: Inference,
        progress,
        p_stable,
        interventions,
        faults,
        injected,
    ) -> dict:
        row: dict[str, Any] = {
            "step": k,
            "state": placement.state,
            "action": placement.action,
            "rank": placement.rank,
            "u": float(placement.point[0]),
            "v": float(placement.point[1]),
            "x": target.x,
            "y": target.y,
            "picked": picked,
            "below": target.below,
            "prediction": prediction,
            "stable": bool(inference.stable),
            "next_state": int(inference.next_state),
        }
        for h in range(self.config.max_height):
            for a in range(N_ACTIONS):
                row[f"lp_h{h}_a{a}"] = float(progress[h, a])
        for h in range(self.config.max_height):
            for a in range(N_ACTIONS):
                row[f"p_h{h}_a{a}"] = float(p_stable[h, a])
        row["interventions"] = json.dumps(interventions)
        row["n_interventions"] = len(interventions)
        row["faults"] = json.dumps(faults)
        row["n_faults"] = len(faults)
        row["injected"] = json.dumps(injected)
        return row

    def _check_numerics(self, agent_state: AgentState, step: int) -> None:
        """Stops before logging a step whose RLS inverse lost precision (`jaxcur.numerics`)."""
        numerics.check_precision(
            f"play {self.config.method}",
            np.asarray(agent_state.predictors.a_inv)[None],
            np.asarray(agent_state.model.counts)[None],
            self.config.agent.alpha,
            DTYPE,
            step,
        )

    def _save(self) -> None:
        """Log first, then the checkpoint: a crash between the two is undone on resume."""
        if self.rows:
            self.writer.write(
                LOG_NAME, lambda tmp: _log_frame(self.rows).to_parquet(tmp, index=False)
            )
        leaves = jax.tree.leaves(self.agent_state)
        meta = {"step": self.step, "model": self.model.to_dict(), "n_leaves": len(leaves)}
        arrays = {f"agent_{i}": np.asarray(leaf) for i, leaf in enumerate(leaves)}
        arrays["physics"] = self.rig.physics_state()
        arrays["meta"] = np.array(json.dumps(meta))
        with self.writer.atomic(CHECKPOINT_NAME) as tmp, open(tmp, "wb") as handle:
            np.savez(handle, **arrays)

    def _load(self, path: Path) -> None:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            template = self._init(self.params)
            treedef = jax.tree.structure(template)
            leaves = [jnp.asarray(data[f"agent_{i}"]) for i in range(meta["n_leaves"])]
            physics = np.array(data["physics"])
        self.agent_state = jax.tree.unflatten(treedef, leaves)
        self.model = WorldModel.from_dict(meta["model"])
        self.step = int(meta["step"])
        self.rig.restore_physics(physics)
        log = self.run_dir / LOG_NAME
        rows = read_log(self.run_dir).to_dict("records") if log.exists() else []
        self.rows = [_plain(r) for r in rows[: self.step]]  # drop a row the checkpoint lacks


def identity(config: PlayConfig, robot: Mapping[str, Any]) -> dict:
    """A play run's identity: its typed config and the robot section (`video`, `frames` and
    `progress` only show the run, `resume` only says how to start it)."""
    plain = signals.with_sources(dataclasses.asdict(config), [config.method])
    return store.identity("play", plain | {"robot": dict(robot)})


def open_player(
    run_dir: str | Path,
    config: PlayConfig,
    robot: Mapping[str, Any],
    resume: bool,
    make_rig: Callable[[Path], Rig],
    on_frame: Callable[[np.ndarray], None] | None = None,
) -> Player | None:
    """The started Player for a run in `run_dir`, after checking what the directory holds.

    Nothing is written before every check has passed. A fresh run (`resume` false) starts in
    an empty directory, or where a run was killed before it logged anything (its files are
    removed first); a directory holding this finished run gives None. `resume` continues a
    run of the same identity, where only `interactions` may grow; a finished run asked for
    the interactions it has gives None.

    Args:
      make_rig: builds the rig given the path of its calibration file (read if it exists,
        else made and written there).

    Raises:
      store.RunRefusedError: the directory holds another run, a log a fresh run would replace,
        no run to resume, or more interactions than asked for; the message says what to do.
      store.CorruptRunError: a file to resume from cannot be read, naming it.
    """
    run_dir = Path(run_dir)
    ident = identity(config, robot)
    state, marker = store.read_marker(run_dir)
    if not resume:
        if state == "running" and (run_dir / LOG_NAME).exists():
            raise store.RunRefusedError(
                f"{run_dir} holds an unfinished play run and its log; pass resume=true to "
                "continue it, or choose another run directory"
            )
        if state == "finished" and _extends(marker, ident):
            held = marker["config"]["interactions"]
            hint = (
                f"pass resume=true to extend it to {config.interactions}"
                if config.interactions > held
                else f"it cannot shrink to interactions={config.interactions}"
            )
            raise store.RunRefusedError(
                f"{run_dir} holds a finished play run of {held} interactions; {hint}, or "
                "choose another run directory"
            )
        writer = store.begin(run_dir, ident)
        if writer is None:
            return None
        player = Player(config, make_rig(writer.path(CALIBRATION_NAME)), run_dir, on_frame)
        player.start(writer)
        return player
    if state not in ("running", "finished") or not (run_dir / CHECKPOINT_NAME).exists():
        raise store.RunRefusedError(
            f"resume=true, but {run_dir} holds no play run to resume (no {CHECKPOINT_NAME}); "
            "leave resume=false to start one"
        )
    if not _extends(marker, ident) and not store.same_identity(marker, ident):
        saved, wanted = (_fixed(m) for m in (marker, ident))
        raise store.RunRefusedError(
            f"{run_dir} holds a play run of another config "
            f"({store.describe_difference(saved, wanted)}); resume=true continues only the "
            f"same config, where only {', '.join(GROWS_ON_RESUME)} may change"
        )
    if state == "finished":
        store.verify(run_dir)  # a finished run is continued only if its files are intact
    player = Player(config, make_rig(run_dir / CALIBRATION_NAME), run_dir, on_frame)
    player.load()
    if state == "finished" and player.step == config.interactions:
        return None
    player.start(store.reopen(run_dir, marker, ident))
    return player


def _fixed(ident: Mapping[str, Any]) -> dict:
    """An identity without the keys that may grow on resume."""
    config = {k: v for k, v in ident["config"].items() if k not in GROWS_ON_RESUME}
    return {"kind": ident.get("kind"), "config": config}


def _extends(marker: Mapping[str, Any], ident: Mapping[str, Any]) -> bool:
    """Whether `ident` is the run of `marker` with other `interactions`."""
    return store.same_identity(_fixed(marker), _fixed(ident)) and not store.same_identity(
        marker, ident
    )


def read_log(run_dir: str | Path) -> pd.DataFrame:
    """The interaction log of a run; safe to call while the run is writing it."""
    return read_parquet(Path(run_dir) / LOG_NAME)


class _Clock:
    """Accumulates host compute time over `with` blocks."""

    def __init__(self) -> None:
        self.seconds = 0.0

    def __enter__(self) -> _Clock:
        self._t = time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.seconds += time.perf_counter() - self._t

    @property
    def ms(self) -> float:
        return 1000.0 * self.seconds


def _plain(row: Mapping) -> dict:
    """A parquet row back to Python scalars (None for nulls)."""
    out = {}
    for key, value in row.items():
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, float) and math.isnan(value) and key == "below":
            value = None
        out[key] = value
    return out


def _log_frame(rows: list[dict]) -> pd.DataFrame:
    frame = pd.DataFrame(rows)
    frame["below"] = frame["below"].astype("string")
    return frame


def _stack_under(model: WorldModel, rig: Rig, point, state: int) -> str | None:
    """The top block of the height-`state` stack nearest the placement point."""
    if state == 0:
        return None
    u, v = point
    best, best_d = None, math.inf
    for stack in model.stacks():
        if len(stack) != state:
            continue
        top = model.blocks[stack[-1]]
        pu, pv = rig.calibration.table_to_pixel(np.array([top.x, top.y, top.top_z]))
        d = math.hypot(pu - u, pv - v)
        if d < best_d:
            best, best_d = stack[-1], d
    return best
