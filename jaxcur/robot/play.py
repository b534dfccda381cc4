"""The curious play loop: the paper's 12-step procedure (§III-B) on a robot.

One interaction: (1) snapshot, (2) perception, (3) memory update, (4) the value system ranks
the available (state, action) pairs, (5) attention finds a placement point for the best pair
the scene admits, (6) a block outside that field is picked at random, (7) the motor
primitives move it, (8) the predictor predicts, (9–10) the outcome is perceived and
inferred, (11) the predictor, transition model and values are updated. The agent is the
batch engine's (`jaxcur.core.agent.make_agent`), one agent, unbatched, each function jitted once.

The steps live in `pipeline/` (`frame`: perception and memory per frame; `choice`: the
ranking, attention's search and the safety monitor; `teacher`: when a teacher steps in);
this module runs them in order, with the retries and the fault bookkeeping (`rundir` opens
and checks the run directory). After every
interaction one `log.Record` is appended to `interactions.parquet` and the learner, the
world model and (on the stand-in) the physics state are checkpointed atomically
(`checkpoint`). Every random draw of an interaction comes from (seed, interaction), so a
resumed run repeats exactly what the uninterrupted run would have done.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from jaxcur.core import signals
from jaxcur.core.agent import AgentState, make_agent, tables
from jaxcur.core.checks import ConfigError, check_int, check_seed
from jaxcur.core.constants import N_ACTIONS
from jaxcur.core.params import AgentConfig, agent_params, check_alpha
from jaxcur.engine import numerics
from jaxcur.io import store
from jaxcur.robot import checkpoint, log
from jaxcur.robot.checkpoint import CHECKPOINT_NAME, Checkpoint
from jaxcur.robot.geometry import BLOCK_SIZE, IMAGE_HW, MAX_HEIGHT, PLAY_AREA
from jaxcur.robot.log import LOG_NAME, Record
from jaxcur.robot.pipeline import frame, memory, motor
from jaxcur.robot.pipeline.attention import Scene
from jaxcur.robot.pipeline.calibration import Calibration
from jaxcur.robot.pipeline.choice import Choice, Chosen, choose, choose_floor, rank_pairs
from jaxcur.robot.pipeline.memory import Inference, WorldModel
from jaxcur.robot.pipeline.motor import MotorConfig
from jaxcur.robot.pipeline.perception import Detection, PerceptionConfig
from jaxcur.robot.pipeline.safety import SafetyConfig, SafetyMonitor, Verdict
from jaxcur.robot.pipeline.teacher import Hand, Teacher, TeacherNeededError
from jaxcur.robot.reporting.overlay import draw_overlay
from jaxcur.robot.seams import Arm, ArmError, Camera, CameraError
from jaxcur.robot.simtools.faults import FaultConfig

if TYPE_CHECKING:
    from jaxcur.robot.backends.sim import Sim
    from jaxcur.robot.simtools.faults import FaultInjector

DTYPE = "float32"  # the play agent's (make_agent's default)
START_STREAM = 2**32 - 1  # the random stream of the start-up snapshot (interactions use k)


@dataclasses.dataclass(frozen=True)
class PlayConfig:
    """One play run (paper §IV-B: four blocks, towers of at most three)."""

    interactions: int = 150
    seed: int = 0
    method: str = "curiosity"  # any registered signal but an oracle (`jaxcur.core.signals`)
    plugins: tuple[str, ...] = ()  # modules imported first: they register signals of their own
    agent: AgentConfig = dataclasses.field(default_factory=AgentConfig)
    max_height: int = MAX_HEIGHT
    retries: int = 3  # re-perceive / re-grasp attempts before a clean stop
    play_area: tuple[float, float] = PLAY_AREA  # |x|, |y| limits of floor placements, m
    motor: MotorConfig = dataclasses.field(default_factory=MotorConfig)
    safety: SafetyConfig = dataclasses.field(default_factory=SafetyConfig)
    perception: PerceptionConfig = dataclasses.field(default_factory=PerceptionConfig)
    faults: FaultConfig = dataclasses.field(default_factory=FaultConfig)

    def __post_init__(self) -> None:
        for key, minimum in (("interactions", 1), ("retries", 0)):
            check_int(key, getattr(self, key), minimum)
        check_seed("seed", self.seed)  # it keys jax.random.key: 2^32 would be seed 0 again
        if isinstance(self.plugins, str) or not all(isinstance(p, str) for p in self.plugins):
            raise ConfigError(
                f"plugins={self.plugins!r} is not allowed: expected a list of module names"
            )
        signals.load(self.plugins)
        if signals.get(self.method).oracle:
            raise ConfigError(
                f"method={self.method!r} is not allowed on a robot: it is an oracle that "
                "reads the true model u of the simulated world, which a robot does not have; "
                "run it in simulation (fig5.py, sweep.py, bench.py)"
            )
        check_alpha(self.agent.alpha, DTYPE)
        if self.max_height != MAX_HEIGHT:
            raise ConfigError(
                f"max_height={self.max_height!r}: the stand-in's four blocks and the paper "
                f"(§IV-B) limit towers to {MAX_HEIGHT}"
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
    sim: Sim | None = None  # the stand-in (its `get_state`/`set_state` go into checkpoints)
    injector: FaultInjector | None = None
    # the teacher puts a block back on the floor at (x, y): a human at a real rig; on the
    # stand-in, `Sim.set_block`. None: the loop stops and asks for it instead.
    teacher: Hand | None = None
    # the world-side teacher's tidying after a placement settles (blocks left leaning or
    # thrown out of the play area are laid flat on free floor); returns its interventions
    tidy: Callable[[], list[dict]] | None = None
    # metres the arm needs around each finger beyond `safety.margin` (`SafetyMonitor`): the
    # stand-in's articulated arms' (`sim_arms.clearance`); 0 for fingers that go where sent
    clearance: float = 0.0

    def reseed(self, seed: int, step: int) -> None:
        """Gives the stand-in's noise sources the interaction's own streams."""
        for i, part in enumerate((self.camera, self.arm)):
            if hasattr(part, "rng"):
                part.rng = np.random.default_rng([seed, step, 1 + i])

    def physics_state(self) -> np.ndarray:
        """The stand-in's full physics state (empty on real hardware)."""
        return self.sim.get_state() if self.sim is not None else np.zeros(0)

    def restore_physics(self, state: np.ndarray) -> None:
        """Puts the stand-in back into a saved physics state."""
        if self.sim is not None and state.size:
            self.sim.set_state(state)


@dataclasses.dataclass
class Notes:
    """What one interaction gathers on the way: faults seen and interventions made."""

    faults: list[dict] = dataclasses.field(default_factory=list)
    interventions: list[dict] = dataclasses.field(default_factory=list)
    host: _Clock = dataclasses.field(default_factory=lambda: _Clock())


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
        self.safety = SafetyMonitor(
            rig.arm.workspace, config.safety, config.motor, clearance=rig.clearance
        )
        self.teacher = Teacher(rig.teacher, rig.calibration, config.play_area)
        self.rows: list[Record] = []
        self.log_digest = ""  # `log.digest(self.rows)`, extended a row at a time
        self.step = 0
        self.agent_state: AgentState | None = None
        self.model: WorldModel | None = None
        self._area = self._area_pixels()
        self._floor = self._floor_mask()
        self._attended: tuple[WorldModel | None, frame.Attended | None] = (None, None)
        self._last_detections: dict[str, Detection] = {}
        self.writer: store.Run | None = None  # set by `start`

    # ----- the run -----------------------------------------------------------------------
    def load(self, ident: dict) -> None:
        """Reads the run directory's checkpoint and log (writes nothing), to resume the run
        of identity `ident` (`store.identity`).

        Raises:
          store.CorruptRunError: the checkpoint or the log cannot be read, or the checkpoint
            does not belong to this run and log (`Checkpoint.run`, `Checkpoint.log`), naming
            the file, what differs and how to recover.
          store.RunRefusedError: it holds more interactions than `config.interactions`.
        """
        path, log_path = self.run_dir / CHECKPOINT_NAME, self.run_dir / LOG_NAME
        start_over = (
            f"put back the {CHECKPOINT_NAME} written with this log, or start over: move "
            f"{log_path} away and run with resume=false (the run's other files are cleared)"
        )
        try:
            saved = checkpoint.load(path, self._init(self.params))
        except checkpoint.CheckpointError as error:
            raise store.CorruptRunError(
                f"{error}; the log {log_path} is left as it is. To recover, {start_over}"
            ) from None
        try:
            rows = log.read_records(self.run_dir)
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise store.CorruptRunError(
                f"{log_path} cannot be read ({type(error).__name__}: {error})"
            ) from None
        why = _foreign(saved, rows, checkpoint.run_id(ident), self.rig.physics_state())
        if why:
            raise store.CorruptRunError(
                f"{path} does not belong to this run's log {log_path}: {why}. To recover, "
                f"{start_over}"
            )
        self.agent_state, self.model, self.step = saved.agent_state, saved.model, saved.step
        self.rig.restore_physics(saved.physics)
        self.rows = rows[: self.step]  # drop a row the checkpoint lacks
        self.log_digest = saved.log  # `_foreign` checked it is these rows'
        if self.step > self.config.interactions:
            raise store.RunRefusedError(
                f"{self.run_dir} holds {self.step} interactions, more than "
                f"interactions={self.config.interactions}: ask for at least {self.step}"
            )

    def start(self, writer: store.Run) -> None:
        """Writes through `writer` from now on; a fresh run (nothing `load`ed) perceives the
        initial layout (§IV-B: every block alone on the floor) and saves it."""
        self.writer = writer
        if self.agent_state is not None:
            return
        self.agent_state = self._init(self.params)
        self.rig.reseed(self.config.seed, START_STREAM)
        detections = self._perceive(self._snapshot([]))
        self.model = memory.initial_model(detections, self.rig.calibration, self.rig.colours)
        self._save()

    def run(self, progress: Callable[[int, Record], None] | None = None) -> list[Record]:
        """Plays until `config.interactions` interactions are logged."""
        while self.step < self.config.interactions:
            try:
                record = self.interact()
            except ArmError as error:  # the arm holds (backends never switch motors off)
                raise self._stop(f"the arm failed: {error}") from None
            if progress is not None:
                progress(self.step, record)
        return self.rows

    def interact(self) -> Record:
        """One interaction of §III-B; appends its record to the log and checkpoints."""
        cfg, k = self.config, self.step
        started = time.perf_counter()
        rng = np.random.default_rng([cfg.seed, k])
        self.rig.reseed(cfg.seed, k)
        now = Notes()
        injected = None
        if self.rig.injector is not None:
            injected = self.rig.injector.inject(np.random.default_rng([cfg.seed, k, 3]))
        assert self.model is not None, "start the player (`start`) before an interaction"
        image, model = self._look(self.model, now)  # steps 1-3
        if self._teach(lambda: self.teacher.return_strays(model, self._scene, now.interventions)):
            image, model = self._look(model, now)
        with now.host:  # step 4: the value system ranks the pairs the scene admits (§III-A)
            available = self._available(model)
            # the selection's one uniform (stream 2, SPEC §1), as the batch engine draws it
            noise = jax.random.uniform(jax.random.fold_in(jax.random.key(cfg.seed), k), ())
            agent_state, decision = self._act(
                noise, self.agent_state, jnp.asarray(available), self.params
            )
            if not np.isfinite(np.asarray(decision.reward)).all():
                numerics.check_reward(f"play {cfg.method}", np.array([k + 1]), [cfg.seed])
            chosen = (int(decision.state), int(decision.action))
            ranked = rank_pairs(np.asarray(decision.q), available, chosen, rng)
            planned = self._tables(agent_state)
        with now.host:  # steps 5-6: attention, the block to pick, the safety monitor
            found = self._choose(model, ranked, rng, now)
        choice: Choice | None = None
        # The teacher frees one jammed block where the agent's own pair is jammed; where then
        # no placement passes, even on free floor farther out (play would stop), it frees
        # jammed blocks one at a time, as many times as there are blocks, before it stops.
        for teaching in range(len(self.rig.colours)):
            if teaching > 0 and choice is not None:
                break
            if found.jammed and self._teach(
                functools.partial(
                    self.teacher.clear_jam,
                    self._scene(model),
                    found.jammed,
                    rng,
                    now.interventions,
                )
            ):
                image, model = self._look(model, now)
                with now.host:
                    found = self._choose(model, ranked, rng, now)
            elif teaching > 0:
                break
            choice = found.choice or self._choose_floor(model, ranked, rng, now)
        if choice is None:
            raise self._stop("no placement the scene admits passed the safety monitor")
        s, a = choice.placement.state, choice.placement.action
        prediction = float(np.asarray(planned.p_stable)[s, a])  # step 8
        self._emit(
            draw_overlay(
                image,
                list(self._last_detections.values()),
                choice.placement,
                self._attend(model).surfaces,
                label=f"{k}: place {choice.picked} s={s} a={a} P(stable)={prediction:.2f}",
                area=self._area,
            )
        )
        model = self._pick(model, choice.picked, choice.pick, now)  # step 7
        motor.place(
            self.rig.arm,
            choice.place.x,
            choice.place.y,
            s * BLOCK_SIZE,
            choice.place.yaw,
            cfg.motor,
        )
        if self.rig.tidy is not None:
            now.interventions.extend(self.rig.tidy())
        image, new_model, inference = self._outcome(model, choice, now)  # steps 9-10
        agent_state = self._observe(  # step 11
            agent_state,
            jnp.int32(s),
            jnp.int32(a),
            jnp.bool_(inference.stable),
            jnp.int32(inference.next_state),
            self.params,
        )
        self._check_numerics(agent_state, k + 1)
        after = self._tables(agent_state)
        outcome = "stable" if inference.stable else "falling"
        self._emit(
            draw_overlay(
                image,
                list(self._last_detections.values()),
                label=f"{k}: {outcome} -> s'={inference.next_state}",
                area=self._area,
            )
        )
        record = self._record(
            k, choice, prediction, inference, planned, after, now, injected, chosen, available
        )
        record = dataclasses.replace(
            record, host_ms=now.host.ms, wall_s=time.perf_counter() - started
        )
        self.agent_state, self.model = agent_state, new_model
        self.rows.append(record)
        self.log_digest = log.digest([record], self.log_digest)
        self.step = k + 1
        self._save()
        return record

    # ----- steps ---------------------------------------------------------------------------
    def _snapshot(self, faults: list[dict]) -> np.ndarray:
        """Step 1, retrying a failed frame."""
        for attempt in range(self.config.retries + 1):
            try:
                return self.rig.camera.snapshot()
            except CameraError as error:
                faults.append(
                    {
                        "kind": "camera_fail",
                        "handling": "retry",
                        "attempt": attempt,
                        "error": str(error),
                    }
                )
        raise self._stop("the camera gave no frame", faults)

    def _perceive(self, image: np.ndarray) -> dict[str, Detection]:
        """Step 2 (`frame.perceive`), through the stand-in's fault injector if any."""
        lose = self.rig.injector.filter if self.rig.injector is not None else None
        self._last_detections = frame.perceive(image, self.config.perception, lose)
        return self._last_detections

    def _look(self, model: WorldModel, now: Notes) -> tuple[np.ndarray, WorldModel]:
        """Steps 1-3 before acting (`frame.look`): re-perceive while a block is missing."""
        lose = self.rig.injector.filter if self.rig.injector is not None else None
        for attempt in range(self.config.retries + 1):
            image = self._snapshot(now.faults)
            with now.host:
                seen = frame.look(image, model, self.rig.calibration, self.config.perception, lose)
            self._last_detections = seen.detections
            if not seen.inference.missing:
                break
            now.faults.append(
                {
                    "kind": "perception_miss",
                    "handling": "re-perceive",
                    "blocks": list(seen.inference.missing),
                    "attempt": attempt,
                }
            )
        else:
            raise self._stop(f"blocks {list(seen.inference.missing)} stay unseen", now.faults)
        if seen.inference.moved:
            now.faults.append(
                {
                    "kind": "block_moved",
                    "handling": "re-localised",
                    "blocks": list(seen.inference.moved),
                }
            )
        return image, seen.model

    def _outcome(
        self, model: WorldModel, choice: Choice, now: Notes
    ) -> tuple[np.ndarray, WorldModel, Inference]:
        """Steps 9-10: perceive and infer the outcome; re-perceive while a block is missing."""
        for attempt in range(self.config.retries + 1):
            image = self._snapshot(now.faults)
            with now.host:
                detections = self._perceive(image)
                new, inference = memory.update(
                    model, choice.picked, choice.target, detections, self.rig.calibration
                )
            if not inference.missing:
                return image, new, inference
            now.faults.append(
                {
                    "kind": "perception_miss",
                    "handling": "re-perceive",
                    "blocks": list(inference.missing),
                    "attempt": attempt,
                }
            )
        raise self._stop(f"after placing, blocks {list(inference.missing)} stay unseen", now.faults)

    def _attend(self, model: WorldModel) -> frame.Attended:
        """Attention's view of the model (`frame.attend`), computed once per world model."""
        seen, attended = self._attended
        if seen is not model or attended is None:
            attended = frame.attend(model, self.rig.calibration, self._floor)
            self._attended = (model, attended)
        return attended

    def _scene(self, model: WorldModel) -> Scene:
        """Attention's maps of the scene (for its pairs and its search), once per model."""
        return self._attend(model).scene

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

    def _choose(
        self,
        model: WorldModel,
        ranked: list[tuple[int, int]],
        rng: np.random.Generator,
        now: Notes,
    ) -> Chosen:
        """Steps 5-6 (`choice.choose`) on the model's scene."""
        return choose(
            model,
            ranked,
            self._scene(model),
            self.rig.calibration,
            self.safety,
            rng,
            now.interventions,
        )

    def _choose_floor(
        self, model: WorldModel, ranked: list[tuple[int, int]], rng: np.random.Generator, now: Notes
    ) -> Choice | None:
        """The last resort (`choice.choose_floor`): free floor farther out."""
        with now.host:
            return choose_floor(
                model, ranked, self._scene(model), self.rig.calibration, self.safety, rng,
                now.interventions,
            )  # fmt: skip

    def _teach(self, call: Callable[[], bool]) -> bool:
        """Runs a teacher's step; a teacher needed but missing stops the loop cleanly."""
        try:
            return call()
        except TeacherNeededError as error:
            raise self._stop(str(error)) from None

    def _pick(self, model: WorldModel, picked: str, verdict: Verdict, now: Notes) -> WorldModel:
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
                now.faults.append(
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
            now.faults.append(
                {"kind": "grasp_slip", "handling": "retry", "block": picked, "attempt": attempt}
            )
        self.rig.arm.move_out_of_view()
        raise self._stop(f"could not grasp {picked}", now.faults)

    # ----- bookkeeping -------------------------------------------------------------------
    def _record(
        self,
        k: int,
        choice: Choice,
        prediction: float,
        inference: Inference,
        planned: Any,
        after: Any,
        now: Notes,
        injected: dict | None,
        chosen: tuple[int, int],
        admitted: np.ndarray,
    ) -> Record:
        """The interaction's log record (its timings are filled in by the caller)."""
        placement, target = choice.placement, choice.target
        return Record(
            step=k,
            state=placement.state,
            action=placement.action,
            rank=placement.rank,
            u=float(placement.point[0]),
            v=float(placement.point[1]),
            x=target.x,
            y=target.y,
            picked=choice.picked,
            below=target.below,
            prediction=prediction,
            stable=bool(inference.stable),
            next_state=int(inference.next_state),
            learning_progress=log.as_table(planned.learning_progress),
            p_stable=log.as_table(after.p_stable),
            interventions=now.interventions,
            faults=now.faults,
            injected=injected,
            host_ms=0.0,
            wall_s=0.0,
            chosen_state=chosen[0],
            chosen_action=chosen[1],
            admitted=log.as_table(admitted.astype(float)),
        )

    def _area_pixels(self) -> np.ndarray:
        """The play area's corners on the table, in pixels [4, 2] (outlined in the overlays)."""
        ax, ay = self.config.play_area
        corners = np.array([[-ax, -ay, 0.0], [ax, -ay, 0.0], [ax, ay, 0.0], [-ax, ay, 0.0]])
        return np.asarray(self.rig.calibration.table_to_pixel(corners), dtype=float)

    def _floor_mask(self) -> np.ndarray:
        """Pixels where a floor placement may be centred: the play area on the table."""
        mask = np.zeros(IMAGE_HW, dtype=np.uint8)
        cv2.fillConvexPoly(mask, np.rint(self._area).astype(np.int32), 1)
        return mask.astype(bool)

    def _emit(self, image: np.ndarray) -> None:
        if self.on_frame is not None:
            self.on_frame(image)

    def _stop(self, why: str, faults: list[dict] | None = None) -> PlayStoppedError:
        self._save()
        detail = f"; faults: {json.dumps(faults)}" if faults else ""
        return PlayStoppedError(
            f"interaction {self.step}: {why}. The state is saved; fix the scene and rerun "
            f"with resume=true{detail}"
        )

    def _check_numerics(self, agent_state: AgentState, step: int) -> None:
        """Stops before logging a step whose predictor counts are past what the dtype holds
        exactly (`jaxcur.engine.numerics.check_counts`)."""
        counts = np.asarray(agent_state.predictors.counts)[None]
        numerics.check_counts(f"play {self.config.method}", counts, DTYPE, step)

    def _save(self) -> None:
        """Log first, then the checkpoint: a crash between the two is undone on resume."""
        # `start` sets the writer, the learner and the world model before anything is saved
        assert self.writer is not None
        assert self.agent_state is not None and self.model is not None
        if self.rows:
            log.write(self.writer.write, self.rows)
        state = Checkpoint(
            self.step,
            self.agent_state,
            self.model,
            self.rig.physics_state(),
            run=checkpoint.run_id(self.writer.identity),
            log=self.log_digest,
        )
        checkpoint.save(self.writer, state)


def _foreign(saved: Checkpoint, rows: list[Record], run: str, physics: np.ndarray) -> str:
    """Why checkpoint `saved` is not the one written after log `rows` by run `run` (its
    `checkpoint.run_id`) on a backend whose physics state is like `physics`; "" if it is.
    The log may hold one row more: a crash between the log's write and the checkpoint's."""
    if saved.run != run:
        return "it was written by a run of another config (copied from another directory?)"
    if not saved.step <= len(rows) <= saved.step + 1:
        return (
            f"it holds {saved.step} interactions and the log {len(rows)} rows (copied from "
            "another run of this config?)"
        )
    if saved.log != log.digest(rows[: saved.step]):
        return (
            f"the log's first {saved.step} rows are not the ones it was written after (the log "
            "or the checkpoint was replaced)"
        )
    if saved.physics.shape != physics.shape or saved.physics.dtype != physics.dtype:
        return (
            f"its physics state is {list(saved.physics.shape)} {saved.physics.dtype}, this "
            f"backend's {list(physics.shape)} {physics.dtype}"
        )
    return ""


class _Clock:
    """Accumulates host compute time over `with` blocks."""

    def __init__(self) -> None:
        self.seconds = 0.0

    def __enter__(self) -> _Clock:
        self._t = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.seconds += time.perf_counter() - self._t

    @property
    def ms(self) -> float:
        return 1000.0 * self.seconds
