"""Topic profiles: where each drone's streams are in one or several logs, and what conventions they use.

A :class:`TopicProfile` names the odometry and cloud topics (``{i}`` stands for the drone id; a name
without it is *bare*: one log per drone), the twist frame, the frame the clouds are in, and the LiDAR
extrinsic. Built in (:data:`PROFILES`):

============== ================================ ===================================== ===== ==========
profile        odometry                         cloud                                 twist logs
============== ================================ ===================================== ===== ==========
swarm-lio2-sim ``/quad{i}/lidar_slam/odom``     ``/quad{i}/cloud_registered_body``    world one
swarm-lio2     ``/lidar_slam/odom``             ``/cloud_registered_body``            world per drone
marsim         ``/quad_{i}/lidar_slam/odom``    ``/quad_{i}/cloud_registered_body``   world one
fast-lio       ``/Odometry``                    ``/cloud_registered_body``            body  per drone
============== ================================ ===================================== ===== ==========

Any other layout is a YAML file (:func:`load_profile`, docs/log_schema.md), which can also give each
drone its own log, topics and conventions, and an evader from a motion-capture ``PoseStamped`` topic.

:func:`resolve_team` matches logs to drone ids (one log for all; one per drone in drone-id order or
as ``ID=PATH``), picks twist frames and extrinsics, checks that the logs' clocks agree (or aligns them)
and returns a :class:`Team`: one :class:`DroneSource` per drone that has a log.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from ruamel.yaml import YAML

from psto_mj.sim2real.conventions import (
    CLOUD_FRAMES,
    TWIST_FRAMES,
    Extrinsic,
    ExtrinsicWarning,
    TwistCheck,
    TwistConventionWarning,
    differentiated_velocity,
    extrinsic_from_tf,
    twist_warning,
    world_velocity,
)
from psto_mj.sim2real.logio import FlightLog, LogFormatError, LogWarning, Odometry, open_log
from psto_mj.sim2real.schema import (
    SIM_CLOUD_TOPIC,
    SIM_ODOM_TOPIC,
    ClockDisagreementError,
    register_types,
    topic_of,
    topic_regex,
)
from psto_mj.tasks.lidar import LIDAR_OFFSET
from psto_mj.validation import ConfigError, check_choice, check_int, check_positive

__all__ = [
    "DEFAULT_PROFILE",
    "PROFILES",
    "ClockCheck",
    "DroneSource",
    "DroneTopics",
    "Team",
    "TopicProfile",
    "get_profile",
    "load_profile",
    "parse_log_args",
    "resolve_team",
]


@dataclass(frozen=True)
class DroneTopics:
    """One drone's entry in a profile (a field left None takes the profile's default)."""

    odom: str | None = None
    """``nav_msgs/Odometry`` topic."""
    pose: str | None = None
    """``geometry_msgs/PoseStamped`` topic instead of odometry (motion capture; velocity from the pose)."""
    cloud: str | None = None
    log: str | None = None
    """The drone's log (a YAML profile's path, relative to the YAML file)."""
    twist_frame: str | None = None
    cloud_frame: str | None = None
    lidar_offset: tuple[float, ...] | None = None
    body_frame: str | None = None
    lidar_frame: str | None = None

    def __post_init__(self) -> None:
        o = "DroneTopics"
        if self.odom is not None and self.pose is not None:
            raise ConfigError(f"{o}: give odom or pose, not both (got {self.odom!r} and {self.pose!r})")
        if self.twist_frame is not None:
            check_choice(o, "twist_frame", self.twist_frame, TWIST_FRAMES)
        if self.cloud_frame is not None:
            check_choice(o, "cloud_frame", self.cloud_frame, CLOUD_FRAMES)
        if self.lidar_offset is not None:
            Extrinsic.from_values(self.lidar_offset, "profile")  # validates 3 or 6 finite numbers


@dataclass(frozen=True)
class TopicProfile:
    """Topic names and conventions of one kind of log (see the module docstring)."""

    name: str
    odom: str
    cloud: str
    twist_frame: str = "world"
    cloud_frame: str = "body"
    simulated: bool = False
    """The project's own (recorded) logs: the LiDAR extrinsic defaults to the simulated airframe's."""
    lidar_offset: tuple[float, ...] | None = None
    """Default extrinsic (3 or 6 numbers); None: the simulated airframe's or, for real logs, zero."""
    drones: Mapping[int, DroneTopics] = field(default_factory=dict)
    source: Path | None = None
    """The YAML file the profile came from."""

    def __post_init__(self) -> None:
        o = f"TopicProfile {self.name!r}"
        check_choice(o, "twist_frame", self.twist_frame, TWIST_FRAMES)
        check_choice(o, "cloud_frame", self.cloud_frame, CLOUD_FRAMES)
        if self.lidar_offset is not None:
            Extrinsic.from_values(self.lidar_offset, "profile")
        for d in self.drones:
            check_int(o, "drones key", d, 0)

    @property
    def per_drone_logs(self) -> bool:
        """Bare topic names: every drone records its own log."""
        return "{i}" not in self.odom

    def entry(self, drone: int) -> DroneTopics:
        """The drone's topics and conventions, defaults filled in and ``{i}`` replaced."""
        own = self.drones.get(drone, DroneTopics())
        odom = None if own.pose else topic_of(own.odom or self.odom, drone)
        return replace(
            own,
            odom=odom,
            pose=topic_of(own.pose, drone) if own.pose else None,
            cloud=topic_of(own.cloud or self.cloud, drone),
            twist_frame=own.twist_frame or self.twist_frame,
            cloud_frame=own.cloud_frame or self.cloud_frame,
            lidar_offset=own.lidar_offset or self.lidar_offset,
        )

    def drone_ids(self, log: FlightLog) -> list[int]:
        """Drone ids the log's topic names carry in this profile's names (none for bare names)."""
        rx = [topic_regex(p) for p in (self.odom, self.cloud) if "{i}" in p]
        return sorted({int(m.group(1)) for t in log.topics for r in rx if (m := r.match(t))})

    def describe(self) -> str:
        where = f" from {self.source}" if self.source else ""
        return f"profile {self.name}{where} ({self.odom}, {self.cloud}, twist {self.twist_frame})"


PROFILES: dict[str, TopicProfile] = {
    p.name: p
    for p in (
        TopicProfile("swarm-lio2-sim", SIM_ODOM_TOPIC, SIM_CLOUD_TOPIC, "world", simulated=True),
        TopicProfile("swarm-lio2", "/lidar_slam/odom", "/cloud_registered_body", "world"),
        TopicProfile("marsim", "/quad_{i}/lidar_slam/odom", "/quad_{i}/cloud_registered_body", "world"),
        TopicProfile("fast-lio", "/Odometry", "/cloud_registered_body", "body"),
    )
}
DEFAULT_PROFILE = PROFILES["swarm-lio2-sim"]

_DRONE_KEYS = {f for f in DroneTopics.__dataclass_fields__}
_PROFILE_KEYS = {
    "name",
    "base",
    "odom",
    "cloud",
    "twist_frame",
    "cloud_frame",
    "lidar_offset",
    "drones",
    "types",
}


def get_profile(name_or_path: str | Path) -> TopicProfile:
    """A built-in profile by name, or a YAML file (see :func:`load_profile`)."""
    text = str(name_or_path)
    if text in PROFILES:
        return PROFILES[text]
    if text.endswith((".yaml", ".yml")) or Path(text).is_file():
        return load_profile(text)
    raise ValueError(f"--topics {text!r}: not a profile ({', '.join(PROFILES)}) nor a YAML file")


def load_profile(path: str | Path) -> TopicProfile:
    """A profile from YAML: top-level defaults (``base`` a built-in to start from, ``odom``, ``cloud``,
    ``twist_frame``, ``cloud_frame``, ``lidar_offset``), ``drones`` mapping each id to its ``log``,
    ``odom`` or ``pose``, ``cloud`` and conventions, and ``types`` (message type -> .msg file) for
    types the logs do not define. Errors name the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--topics {path}: no such file (built-in profiles: {', '.join(PROFILES)})")
    try:
        data = YAML(typ="safe").load(path.read_text())
    except Exception as err:  # noqa: BLE001 -- a YAML syntax error of any kind: one clear line
        raise ValueError(f"{path}: not valid YAML ({err})") from err
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping with keys {sorted(_PROFILE_KEYS)}")
    if unknown := sorted(set(data) - _PROFILE_KEYS):
        raise ValueError(f"{path}: unknown key(s) {unknown}; allowed: {sorted(_PROFILE_KEYS)}")
    base = PROFILES.get(data.get("base", "swarm-lio2"))
    if base is None:
        raise ValueError(f"{path}: base {data['base']!r} is not a built-in profile ({', '.join(PROFILES)})")
    drones: dict[int, DroneTopics] = {}
    for key, entry in (data.get("drones") or {}).items():
        if not isinstance(entry, dict) or (bad := sorted(set(entry) - _DRONE_KEYS)):
            what = f"unknown key(s) {bad}" if isinstance(entry, dict) else "not a mapping"
            raise ValueError(f"{path}: drones.{key}: {what}; allowed: {sorted(_DRONE_KEYS)}")
        try:
            drone = int(key)
            if "log" in entry:
                entry = {**entry, "log": str((path.parent / str(entry["log"])).resolve())}
            if "lidar_offset" in entry:
                entry = {**entry, "lidar_offset": tuple(entry["lidar_offset"])}
            drones[drone] = DroneTopics(**entry)
        except (ValueError, TypeError) as err:
            raise ValueError(f"{path}: drones.{key}: {err}") from err
    if types := data.get("types"):
        register_types({name: (path.parent / str(f)).read_text() for name, f in types.items()})
    try:
        return TopicProfile(
            name=str(data.get("name", path.stem)),
            odom=str(data.get("odom", base.odom)),
            cloud=str(data.get("cloud", base.cloud)),
            twist_frame=data.get("twist_frame", base.twist_frame),
            cloud_frame=data.get("cloud_frame", base.cloud_frame),
            lidar_offset=tuple(data["lidar_offset"]) if "lidar_offset" in data else None,
            drones=drones,
            source=path,
        )
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err


# ================================================================================================
# Logs -> drones
# ================================================================================================


def parse_log_args(items: Sequence[str]) -> tuple[list[str], dict[int, str]]:
    """Positional LOG arguments: (plain paths in order, {drone id: path} from ``ID=PATH``)."""
    plain, by_id = [], {}
    for item in items:
        key, sep, rest = item.partition("=")
        if sep and key.strip().isdigit():
            drone = int(key)
            if drone in by_id:
                raise ValueError(f"LOG {item!r}: drone {drone} already has the log {by_id[drone]}")
            by_id[drone] = rest
        else:
            plain.append(item)
    if plain and by_id:
        raise ValueError(
            f"give every LOG as ID=PATH or none (got {len(plain)} plain and {len(by_id)} ID=PATH)"
        )
    return plain, by_id


@dataclass(frozen=True)
class ClockCheck:
    """How far clocks may disagree before :func:`resolve_team` refuses (or, asked to, aligns them)."""

    max_offset: float = 60.0
    """Largest plausible difference, s, between two logs' first stamps, or between a log's header stamps
    and its receive times (recordings started by hand, network delays); beyond it a clock is wrong."""

    def __post_init__(self) -> None:
        check_positive("ClockCheck", ("max_offset", self.max_offset))


@dataclass
class DroneSource:
    """Where one drone's streams are and how to read them."""

    drone: int
    log: FlightLog
    odom_topic: str | None
    pose_topic: str | None
    cloud_topic: str | None
    twist_frame: str
    twist_why: str
    cloud_frame: str
    extrinsic: Extrinsic
    body_frame: str | None = None
    lidar_frame: str | None = None
    _odom: Odometry | None = field(default=None, repr=False)

    @property
    def state_topic(self) -> str:
        return self.odom_topic or self.pose_topic or ""

    def has_state(self) -> bool:
        return self.state_topic in self.log.topics

    def has_cloud(self) -> bool:
        return self.cloud_topic is not None and self.cloud_topic in self.log.topics

    def odometry(self, check: TwistCheck = TwistCheck()) -> Odometry:  # noqa: B008 -- frozen
        """The drone's odometry with a **world-frame** ``vel`` (cached; the twist check warns once)."""
        if self._odom is None:
            odom = self.log.odometry(self.state_topic)
            if not odom.has_twist:  # a motion-capture pose: velocity from the pose itself
                v, j, ok = differentiated_velocity(odom.t, odom.pos, window=0.1)
                first = int(np.argmax(ok)) if ok.any() else 0
                v[~ok] = v[first]
                odom = replace(odom, vel=v)
            else:
                if text := twist_warning(odom, self.twist_frame, self.twist_why, check):
                    warnings.warn(TwistConventionWarning(f"{self.log.path}: {text}"), stacklevel=3)
                odom = replace(odom, vel=world_velocity(odom, self.twist_frame))
            self._odom = odom
        return self._odom


@dataclass
class Team:
    """The drones of one replay and their sources (drones without a log are absent)."""

    profile: TopicProfile
    sources: dict[int, DroneSource]
    logs: list[FlightLog]
    notes: dict[str, Any] = field(default_factory=dict)

    def source(self, drone: int) -> DroneSource | None:
        return self.sources.get(drone)

    def describe_topics(self, drone: int) -> str:
        """The profile, the drones with a log and the topics of ``drone``'s log (for error messages)."""
        src = self.sources.get(drone)
        if src is None:
            return self.available()
        listing = ", ".join(f"{t} [{i.msgtype}]" for t, i in src.log.topics.items()) or "none"
        return f"{self.available()}; topics in {src.log.path}: {listing}"

    def available(self) -> str:
        """The profile, the drones that have a log and, for prefixed names, the ids the logs carry."""
        ids = ", ".join(map(str, sorted(self.sources))) or "none"
        text = f"{self.profile.describe()}; drones with a log: {ids}"
        if not self.profile.per_drone_logs:
            found = sorted({d for log in self.logs for d in self.profile.drone_ids(log)})
            text += f"; drone ids in this log: {', '.join(map(str, found)) or 'none'}"
        return text


def resolve_team(
    logs: Sequence[str | Path | FlightLog] | Mapping[int, str | Path | FlightLog],
    pursuers: Sequence[int],
    evader: int | None,
    profile: TopicProfile = DEFAULT_PROFILE,
    *,
    twist_frame: str = "auto",
    lidar_offset: Sequence[float] | None = None,
    extrinsics_from_tf: bool = False,
    align_clocks: bool = False,
    clock: ClockCheck = ClockCheck(),  # noqa: B008 -- frozen
    strict: bool = False,
) -> Team:
    """Match logs to drones and pick each drone's conventions (see the module docstring).

    ``logs``: paths or opened logs, in drone-id order (sorted pursuers and evader), or a mapping
    ``{drone id: log}``; with a one-log profile a single log serves every drone. ``twist_frame``:
    ``auto`` takes the profile's; ``lidar_offset`` (3 or 6 numbers, see :meth:`Extrinsic.from_values`)
    overrides the profile's extrinsic; ``extrinsics_from_tf`` reads it from each log's ``/tf_static``.
    Raises LogFormatError / ClockDisagreementError naming the profile and what the logs hold.
    """
    check_choice("resolve_team", "twist_frame", twist_frame, ("auto", *TWIST_FRAMES))
    if extrinsics_from_tf and lidar_offset is not None:
        raise ValueError("--lidar-offset and --extrinsics-from-tf exclude each other")
    team_ids = sorted({*map(int, pursuers), *([int(evader)] if evader is not None else [])})
    opened: dict[str, FlightLog] = {}

    def get(item: str | Path | FlightLog) -> FlightLog:
        if isinstance(item, FlightLog):
            return item
        key = str(item)
        if key not in opened:
            opened[key] = open_log(key, strict=strict)
        return opened[key]

    assigned: dict[int, FlightLog] = {}
    if isinstance(logs, Mapping):
        assigned = {int(d): get(p) for d, p in logs.items()}
    else:
        items = list(logs)
        by_profile = {d: e.log for d, e in profile.drones.items() if e.log}
        if not items and by_profile:
            assigned = {d: get(p) for d, p in by_profile.items()}
        elif len(items) == 1 and not profile.per_drone_logs:
            one = get(items[0])
            assigned = {d: one for d in team_ids}
        elif len(items) == 1 and len(team_ids) > 1 and not by_profile:
            raise LogFormatError(
                f"{profile.describe()} has bare topic names: every drone records its own log, so "
                f"{len(team_ids)} drones ({', '.join(map(str, team_ids))}) need {len(team_ids)} logs in "
                f"drone-id order or as ID=PATH; got one ({items[0]}). For a one-log prefixed layout use "
                f"--topics {', '.join(n for n, p in PROFILES.items() if not p.per_drone_logs)}"
            )
        else:
            if len(items) != len(team_ids):
                raise LogFormatError(
                    f"{len(items)} logs for {len(team_ids)} drones ({', '.join(map(str, team_ids))}, "
                    f"in drone-id order) with {profile.describe()}: give one log per drone, or name "
                    f"each as ID=PATH (without --evader the evader needs no log)"
                )
            assigned = {d: get(p) for d, p in zip(team_ids, items, strict=True)}
    if unknown := sorted(set(assigned) - set(team_ids)):
        raise LogFormatError(
            f"logs given for drone(s) {unknown}, which are neither --pursuers "
            f"{','.join(map(str, pursuers))} nor --evader {evader}"
        )
    team_logs = list({id(v): v for v in assigned.values()}.values())
    team = Team(profile, {}, team_logs)
    for d in team_ids:
        if d not in assigned:
            continue
        entry = profile.entry(d)
        tf = entry.twist_frame if twist_frame == "auto" else twist_frame
        why = f"{profile.name} profile" if twist_frame == "auto" else f"--twist-frame {twist_frame}"
        team.sources[d] = DroneSource(
            d, assigned[d], entry.odom, entry.pose, entry.cloud if d in pursuers else None,
            tf, why, entry.cloud_frame or "body", Extrinsic(), entry.body_frame, entry.lidar_frame,
        )  # fmt: skip
    _check_clocks(team, align_clocks, clock)
    for d in pursuers:
        if (src := team.sources.get(d)) is not None:
            src.extrinsic, src.cloud_frame = _extrinsic(src, profile, lidar_offset, extrinsics_from_tf)
    _warn_guessed_extrinsics(team, pursuers)
    return team


def _extrinsic(
    src: DroneSource, profile: TopicProfile, flag: Sequence[float] | None, from_tf: bool
) -> tuple[Extrinsic, str]:
    entry = profile.entry(src.drone)
    if from_tf:
        if not (src.has_cloud() and src.has_state()):
            return Extrinsic(source="none (no cloud)"), src.cloud_frame
        odom = _peek_odometry(src)
        body = src.body_frame or (odom.child_frame_id if odom is not None else "")
        first = next(src.log.clouds(src.cloud_topic).frames(), None)  # type: ignore[arg-type]
        return extrinsic_from_tf(src.log, body, first.frame_id if first else body, src.lidar_frame)
    if flag is not None:
        return Extrinsic.from_values(flag, "--lidar-offset"), src.cloud_frame
    if entry.lidar_offset is not None:
        return Extrinsic.from_values(entry.lidar_offset, f"{profile.name} profile"), src.cloud_frame
    if profile.simulated:
        return Extrinsic(tuple(LIDAR_OFFSET.tolist()), source="simulated airframe"), src.cloud_frame  # type: ignore[arg-type]
    return Extrinsic(source="zero (no extrinsic given)"), src.cloud_frame


def _peek_odometry(src: DroneSource) -> Odometry | None:
    """The raw odometry for a look at its clocks and frames; its warnings come when it is read for use."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return src.log.odometry(src.state_topic)
        except LogFormatError:
            return None


def _warn_guessed_extrinsics(team: Team, pursuers: Sequence[int]) -> None:
    guessed = [d for d in pursuers if (s := team.sources.get(d)) and s.extrinsic.source.startswith("zero")]
    if guessed:
        warnings.warn(
            ExtrinsicWarning(
                f"{team.profile.describe()}: no LiDAR extrinsic for pursuer(s) "
                f"{', '.join(map(str, guessed))}; "
                f"using zero (LiDAR at the body origin, axes aligned). Pass --lidar-offset "
                f"X,Y,Z[,ROLL,PITCH,YAW] or --extrinsics-from-tf (when the log has /tf_static)"
            ),
            stacklevel=3,
        )


def _check_clocks(team: Team, align: bool, clock: ClockCheck) -> None:
    """Refuse (or align) logs whose clocks disagree: header stamps against receive times within a log,
    and first odometry stamps across the logs of one flight."""
    limit_ns = int(clock.max_offset * 1e9)
    starts: dict[int, tuple[int, int]] = {}  # id(log) -> (first stamp ns, drone)
    for d, src in sorted(team.sources.items()):
        if not src.has_state():
            continue
        if (odom := _peek_odometry(src)) is None:
            continue  # unreadable: reported where the stream is used
        lag_ns = int(np.median(odom.log_time * 1e9 - odom.stamp_ns.astype(np.float64)))
        if abs(lag_ns) > limit_ns and not src.log.recv_shift_ns:
            text = (
                f"{src.log.path}: {odom.topic}: receive times are {lag_ns / 1e9:+.3f} s from the header "
                f"stamps (median), more than {clock.max_offset:g} s: the recorder's clock and the sensor's "
                f"disagree, so teammate messages would arrive at the wrong time"
            )
            if not align:
                raise ClockDisagreementError(f"{text}. Sync the clocks, or pass --align-clocks")
            src.log.recv_shift_ns = -lag_ns
            warnings.warn(
                LogWarning(f"{text}; --align-clocks: receive times shifted by {-lag_ns / 1e9:+.3f} s"),
                stacklevel=3,
            )
        starts.setdefault(id(src.log), (int(odom.stamp_ns[0]), d))
    if len(starts) < 2:
        return
    logs = {id(s.log): s.log for s in team.sources.values()}
    ref_start, ref_drone = min(starts.values(), key=lambda x: x[1])
    far = {k: v for k, v in starts.items() if abs(v[0] - ref_start) > limit_ns}
    if not far:
        return
    listing = "; ".join(
        f"drone {d}: {logs[k].path} starts at {s / 1e9:.3f} s ({(s - ref_start) / 1e9:+.3f} s)"
        for k, (s, d) in sorted(starts.items(), key=lambda kv: kv[1][1])
    )
    if not align:
        raise ClockDisagreementError(
            f"the logs' clocks disagree by more than {clock.max_offset:g} s ({listing}). Sync them, or pass "
            f"--align-clocks to shift each log so that its first odometry stamp meets drone {ref_drone}'s"
        )
    for k, (s, _) in far.items():
        logs[k].stamp_shift_ns += ref_start - s
        logs[k].recv_shift_ns += ref_start - s
    warnings.warn(
        LogWarning(
            f"--align-clocks: shifted the logs' clocks to meet drone {ref_drone}'s first stamp ({listing})"
        ),
        stacklevel=3,
    )
    team.notes["clock_shifts_s"] = {str(logs[k].path): (ref_start - s) / 1e9 for k, (s, _) in far.items()}
