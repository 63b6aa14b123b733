"""The composer pursuit task: N pursuer quadrotors against one faster APF evader.

Timing. The policy acts every ``control_dt`` (10 Hz); the cascaded flight controllers and
the physics run every ``physics_dt`` (200 Hz). Composer's own substep loop costs several
microseconds of Python per physics step, half an ``mj_step`` of this world, so the task
tells composer that a control step is one "substep" and runs the flight-controller loop
(:mod:`psto_mj.tasks.flight_loop`, compiled) inside it; composer performs the last physics
step (plain ``mj_step``: the environment is built with ``legacy_step=False``).
``env.physics.timestep()`` is the true physics step.

Per control step: the action (N, 2) body-frame velocities is clipped to the speed limit;
the evader's APF runs on the true state; the flight loop runs; then outcome, perception
(LiDAR, radio link, PSTO) and reward are computed once and cached for the observables.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
from dm_control import composer
from dm_control.composer.observation import observable

from psto_mj.control.controllers import CascadedController, at_speed_limit, clip_speed
from psto_mj.control.guard import guard_velocity
from psto_mj.geometry import quat_to_mat
from psto_mj.models.constants import TOUCH_SENSOR, airframe
from psto_mj.palette import EVADER_RGBA, PURSUER_RGBA
from psto_mj.tasks.arena import CircularArena, sample_layout
from psto_mj.tasks.config import TaskConfig
from psto_mj.tasks.evader import APFEvader
from psto_mj.tasks.flight_loop import FlightLoop
from psto_mj.tasks.kernels import (
    DIVERGENCE_IDX,
    GLOBAL_STATE_DIM,
    OUTCOME_CODES,
    global_state_rows,
    outcome_code,
)
from psto_mj.tasks.lidar import Lidar
from psto_mj.tasks.perception import Perception, intent_dim
from psto_mj.tasks.quadrotor import ANGULAR_DRAG, LINEAR_DRAG, Quadrotor, layout_indices
from psto_mj.tasks.randomization import AirframeState
from psto_mj.tasks.rewards import TERMS, dense_terms, total_reward
from psto_mj.tasks.state import OBSERVED_PERCEPT, DroneStates, Percept


class PursuitTask(composer.Task):
    """Multi-pursuer, single-evader pursuit in a circular arena with box obstacles.

    Args:
        config: the task configuration (validated on creation).
    """

    def __init__(self, config: TaskConfig | None = None) -> None:
        self.config = cfg = config or TaskConfig()
        self._arena = CircularArena(cfg.arena)
        n = cfg.num_pursuers
        self._pursuers = [Quadrotor(f"pursuer_{i}", "pursuer", PURSUER_RGBA[i]) for i in range(n)]
        self._evader = Quadrotor("evader", "evader", EVADER_RGBA)
        self._drones = [*self._pursuers, self._evader]
        for drone in self._drones:
            self._arena.add_free_entity(drone)
        self.set_timesteps(control_timestep=cfg.control_dt, physics_timestep=cfg.physics_dt)
        self._controller = CascadedController(n + 1, cfg.physics_dt, config=cfg.controller)
        self._footprint = airframe().footprint_radius
        self._evader_policy = APFEvader(
            cfg.evader,
            cfg.evader_speed,
            cfg.arena.radius,
            cfg.arena.obstacle_size / 2,
            cfg.capture_radius,
            cfg.pursuer_max_speed,
            cfg.control_dt,
        )
        self.outcome = "running"
        self.step_count = 0
        self.obstacles = np.zeros((0, 2))
        self.reward_terms: dict[str, float] = {}
        self.episode_terms: dict[str, float] = {}
        """Sums of the unweighted dense reward terms over the current episode, "reward/<term>"."""
        self.collided_with: list[str] = []
        self._reward = 0.0
        self._rng = np.random.default_rng(0)
        self._in_episode = False
        self._build_observables()

    # ------------------------------------------------------------------ composer API
    @property
    def root_entity(self) -> CircularArena:
        return self._arena

    @property
    def physics_steps_per_control_step(self) -> int:
        # One composer substep = the whole flight-controller loop (see the module docstring).
        return 1

    @property
    def pursuers(self) -> list[Quadrotor]:
        return self._pursuers

    @property
    def evader(self) -> Quadrotor:
        return self._evader

    @property
    def arena(self) -> CircularArena:
        return self._arena

    @property
    def num_pursuers(self) -> int:
        return self.config.num_pursuers

    @property
    def evader_mode(self) -> str:
        return self._evader_policy.mode

    @property
    def task_observables(self) -> dict:
        return self._observables

    def action_spec(self, physics):
        from dm_env import specs

        v = self.config.pursuer_max_speed
        return specs.BoundedArray((self.num_pursuers, 2), np.float64, -v, v, name="body_velocity")

    def configure_episodes(self, **changes) -> None:
        """Change episode conditions from the next reset on, without rebuilding the world.

        Accepts ``evader_speed``, ``num_obstacles`` and ``capture_radius`` (the curriculum moves
        these); the team size and the arena are fixed by the compiled model.
        """
        allowed = {"evader_speed", "num_obstacles", "capture_radius"}
        unknown = set(changes) - allowed
        if unknown:
            raise ValueError(f"configure_episodes accepts {sorted(allowed)}, got {sorted(unknown)}")
        self.config = dataclasses.replace(self.config, **changes)
        self._evader_policy.set_conditions(self.config.evader_speed, self.config.capture_radius)

    def after_compile(self, physics, random_state) -> None:
        model = physics.model.ptr
        self._layout = layout_indices(physics, self._drones)
        dofs = self._layout["qvel"][:, None] + np.arange(6)
        model.dof_damping[dofs[:, :3]] = LINEAR_DRAG
        model.dof_damping[dofs[:, 3:]] = ANGULAR_DRAG
        self._nominal = AirframeState.read(model, self._layout)
        self._controller.bind_mujoco_layout(self._layout["qpos"], self._layout["qvel"], self._layout["ctrl"])
        self._qpos_idx = self._layout["qpos"][:, None] + np.arange(7)
        self._qvel_idx = self._layout["qvel"][:, None] + np.arange(6)
        owner = np.full(model.ngeom, -1, dtype=np.int64)
        for i, geoms in enumerate(self._layout["geoms"]):
            owner[geoms] = i
        self._geom_owner = owner
        sensors = [physics.bind(d.mjcf_model.find("sensor", TOUCH_SENSOR)).element_id for d in self._drones]
        self._touch_adr = model.sensor_adr[sensors].astype(np.int64)
        self._obstacle_geoms = np.array([physics.bind(g).element_id for g in self._arena.obstacles])
        cfg = self.config
        lidar = Lidar(
            cfg.lidar,
            self._layout["body"][: self.num_pursuers],
            cfg.arena.radius,
            cfg.arena.wall_segments,
            cfg.arena.wall_height,
        )
        self._perception = Perception(cfg, lidar)

    def initialize_episode(self, physics, random_state) -> None:
        cfg = self.config
        self._rng = rng = np.random.default_rng(random_state.randint(0, 2**31 - 1, size=4))
        model, data = physics.model.ptr, physics.data.ptr
        self._model, self._data = model, data
        self._qpos_view, self._qvel_view = data.qpos, data.qvel
        self._flight = FlightLoop(model, data, self._controller, self._touch_adr, cfg.substeps)

        self._airframe = self._nominal.randomized(cfg.randomization, rng)
        self._airframe.write(model, data, self._layout)

        layout = sample_layout(
            rng, cfg.arena, cfg.num_pursuers, cfg.num_obstacles, cfg.spawn_distance, cfg.spawn_spread
        )
        self.obstacles = layout.obstacles
        self._arena.place_obstacles(physics, layout.obstacles)
        starts = np.vstack([layout.pursuers, layout.evader[None]])
        for i, (x, y) in enumerate(starts):
            a = self._layout["qpos"][i]
            data.qpos[a : a + 7] = (x, y, cfg.flight_altitude, 1.0, 0.0, 0.0, 0.0)
            b = self._layout["qvel"][i]
            data.qvel[b : b + 6] = 0.0
        # Rotors spin at their hover thrust, so episodes start in steady flight.
        hover = self._airframe.mass * 9.81 / 4 / self._airframe.thrust_gain.mean(axis=1)
        for i, c in enumerate(self._layout["ctrl"]):
            data.act[model.actuator_actadr[c] : model.actuator_actadr[c] + 4] = hover[i]
            data.ctrl[c : c + 4] = hover[i]
        self._controller.reset(cfg.flight_altitude, 0.0)
        self._evader_policy.reset(rng, heading=np.array([1.0, 0.0]))

        self.outcome = "running"
        self.step_count = 0
        self.collided_with = []
        self._collided = np.zeros(cfg.num_pursuers, dtype=bool)
        self._prev_action = np.zeros((cfg.num_pursuers, 2))
        self._reward = 0.0
        self.reward_terms = {}
        self.episode_terms = {f"reward/{k}": 0.0 for k in TERMS}
        self._warnings0 = self._warning_count(data)
        self._warning_numbers = data.warning.number  # a live view of mjData.warning[:].number
        self._snapshot_valid = False
        self._in_episode = True
        self._perception.reset(rng)

    def before_step(self, physics, action, random_state) -> None:
        n = self.num_pursuers
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (n, 2):
            raise ValueError(
                f"action must have shape ({n}, 2) (body-frame vx, vy per pursuer, m/s), got {action.shape}"
            )
        fly = at_speed_limit if self.config.full_speed else clip_speed
        cmd = fly(action, self.config.pursuer_max_speed)
        self._prev_action = cmd
        state = self._read_state()
        evader_cmd = self._evader_policy(
            state.pos[n, :2], state.vel[n, :2], state.pos[:n, :2], self.obstacles
        )
        self._controller.set_velocity(cmd, frame="heading", drones=slice(0, n))
        cfg = self.config
        if cfg.guard.enabled:  # on the world-frame references set_velocity has just written
            self._controller.v_ref[:n] = self._guarded(
                self._controller.v_ref[:n], state.pos[:n], cfg.pursuer_max_speed
            )
        if cfg.evader.brake:
            evader_cmd = self._guarded(evader_cmd, state.pos[n : n + 1], cfg.evader_speed)
        self._controller.set_velocity(evader_cmd.reshape(1, 2), frame="world", drones=slice(n, n + 1))

    def _guarded(self, v: np.ndarray, pos: np.ndarray, max_speed: float) -> np.ndarray:
        """World-frame commands ``v`` of the drones at ``pos`` behind the collision guard."""
        cfg = self.config
        half = cfg.arena.obstacle_size / 2
        return guard_velocity(
            v, pos, self.obstacles, half, cfg.arena.radius, self._footprint, cfg.guard, max_speed
        )

    def before_substep(self, physics, action, random_state) -> None:
        touched = self._flight.run()
        if touched[: self.num_pursuers].any():
            self._record_touch(touched)

    def after_step(self, physics, random_state) -> None:
        # mj_step leaves poses of the state before its integration; sensors, LiDAR and renderers
        # want the current ones. Kinematics alone is enough (1.7 us; the touch sensors of this
        # state are read after the next physics step).
        mujoco.mj_kinematics(self._model, self._data)
        touched = self._data.sensordata[self._touch_adr] > 0
        if touched[: self.num_pursuers].any():
            self._record_touch(touched)
        self.step_count += 1
        self._update_snapshot()
        self.outcome = self._judge_outcome()
        self._reward = total_reward(self.reward_terms, self.outcome, self.config.reward)
        for k, v in self.reward_terms.items():
            self.episode_terms[f"reward/{k}"] += v

    def get_reward(self, physics) -> float:
        return self._reward

    def get_discount(self, physics) -> float:
        # Bootstrapping continues through a time limit, not through a terminal event.
        return 0.0 if self.outcome in ("capture", "collision", "escape", "error") else 1.0

    def should_terminate_episode(self, physics) -> bool:
        return self.outcome != "running"

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _warning_count(data: mujoco.MjData) -> int:
        """Divergence warnings so far (bad qacc / qvel / qpos); MuJoCo resets a diverged state itself."""
        return int(data.warning.number[DIVERGENCE_IDX].sum())

    def _read_state(self) -> DroneStates:
        qpos = self._qpos_view[self._qpos_idx]
        qvel = self._qvel_view[self._qvel_idx]
        return DroneStates(qpos[:, :3], qpos[:, 3:7], qvel[:, :3], qvel[:, 3:6])

    def _record_touch(self, touched: np.ndarray) -> None:
        """Pursuers whose touch sensor fired have collided; name what they hit when a contact is
        still there to look at (it may already have separated within the control step)."""
        owner, n, data = self._geom_owner, self.num_pursuers, self._data
        hits: dict[int, str] = {}
        for c in data.contact[: data.ncon]:
            a, b = owner[c.geom1], owner[c.geom2]
            for me, other, other_geom in ((a, b, c.geom2), (b, a, c.geom1)):
                if 0 <= me < n and other != me:
                    hits[me] = (
                        "evader"
                        if other == n
                        else (mujoco.mj_id2name(self._model, mujoco.mjtObj.mjOBJ_GEOM, other_geom) or "geom")
                    )
        for me in np.flatnonzero(touched[:n]):
            # A pursuer touching the evader has caught it, not hit something.
            if not self._collided[me] and hits.get(me) != "evader":
                self._collided[me] = True
                self.collided_with.append(f"pursuer_{me}: {hits.get(me, 'contact')}")

    def _judge_outcome(self) -> str:
        cfg, n = self.config, self.num_pursuers
        code = outcome_code(
            self._state.pos,
            n,
            self._qpos_view,
            self._qvel_view,
            self._warning_numbers,
            self._warnings0,
            self._collided,
            cfg.capture_radius,
            cfg.arena.radius,
        )
        if code == 0 and self.step_count >= cfg.episode_steps:
            return "timeout"
        return OUTCOME_CODES[code]

    def _update_snapshot(self) -> None:
        """Compute everything the observables and the reward need, once per control step."""
        self._state = s = self._read_state()
        n = self.num_pursuers
        self._snap = snap = self._perception.update(
            self._model, self._data, self.step_count * self.config.control_dt, s, self.obstacles, self._rng
        )
        self.reward_terms = dense_terms(
            s.pos[:n, :2],
            s.vel[:n, :2],
            s.pos[n, :2],
            s.vel[n, :2],
            snap.min_range,
            self.config.reward,
        )
        self._snapshot_valid = True

    def observation_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shapes of the observation dict's arrays."""
        n, p = self.num_pursuers, self.config.psto
        return {
            "psto": (n, 2, p.rows, p.cols),
            "proprio": (n, 12),
            "pursuer_pos": (n, 3),
            "pursuer_vel": (n, 3),
            "evader_pos": (3,),
            "evader_vel": (3,),
            "global_state": (n, GLOBAL_STATE_DIM),
            "teammate_est": (n, n, 6),
            "evader_est": (n, 7),
            "intent": (n, intent_dim(p)),
        }

    def _get(self, key: str) -> np.ndarray:
        if not self._in_episode:  # composer sizes its buffers before the first episode
            return np.zeros(self.observation_shapes()[key], dtype=np.float32)
        if not self._snapshot_valid:  # the first observation of an episode, after composer's forward
            self._update_snapshot()
        if key in OBSERVED_PERCEPT:
            return getattr(self._snap, key)
        return self._derived(key)

    def _derived(self, key: str) -> np.ndarray:
        s, n = self._state, self.num_pursuers
        if key == "proprio":
            return self._perception.proprio(s, self._prev_action, self._rng)
        if key == "pursuer_pos":
            return s.pos[:n].copy()
        if key == "pursuer_vel":
            return s.vel[:n].copy()
        if key == "evader_pos":
            return s.pos[n].copy()
        if key == "evader_vel":
            return s.vel[n].copy()
        if key == "global_state":
            return self.global_state()
        raise KeyError(key)

    @property
    def state(self) -> DroneStates:
        """True state of all drones at the last control step (pursuers first, evader last)."""
        if not self._snapshot_valid:
            self._update_snapshot()
        return self._state

    @property
    def perception(self) -> Percept:
        """This control step's perception: PSTO, clouds, estimates, evader prediction."""
        if not self._snapshot_valid:
            self._update_snapshot()
        return self._snap

    def global_state(self) -> np.ndarray:
        """Privileged, agent-relative state (N, GLOBAL_STATE_DIM) for the centralised critic."""
        cfg, s = self.config, self._state
        out = np.zeros((self.num_pursuers, GLOBAL_STATE_DIM), dtype=np.float32)
        scalars = np.array([self.step_count / cfg.episode_steps, cfg.capture_radius, cfg.evader_speed])
        global_state_rows(s.pos, s.vel, self.obstacles.reshape(-1, 2), cfg.arena.radius, scalars, out)
        return out

    def _build_observables(self) -> None:
        self._observables = {}
        for key in self.observation_shapes():
            obs = observable.Generic(lambda physics, k=key: self._get(k))
            obs.enabled = True
            self._observables[key] = obs

    def body_rotations(self) -> np.ndarray:
        """World-from-body rotation matrices (N+1, 3, 3) of all drones, pursuers first."""
        return quat_to_mat(self._state.quat)
