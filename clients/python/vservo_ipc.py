"""vservo's iceoryx2 messages and services for Python clients (ctypes over iceoryx2 0.10).

The structs mirror ``ipc-schema/include/vservo_ipc.h`` field for field; the test
``tests/tests/all/client_kit.rs`` checks every struct's size, alignment and field offsets and
every enum value against the Rust definitions, and runs the two examples of ``examples/``
against a lockstep plant and daemon.

- ``Client(prefix)``: a node on a prefix (``--prefix``, else ``$VSERVO_PREFIX``, else
  ``vservo``) with the iceoryx2 config vservo uses (``$VSERVO_ICEORYX2_CONFIG``, else
  iceoryx2's own lookup), so it sees the same services as ``vservo-daemon`` and ``iox2``.
- ``client.subscriber(JointState)``: a subscriber of the message's topic; ``receive()`` returns
  a copy of the next message or ``None``.
- ``client.daemon_control()``: the daemon's control service: ``load_reference``, ``start``,
  ``stop``, ``status``, ``clear_fault``.
- ``load_reference_json(path)``: a planner ``reference.json`` as the wire's header and segments,
  with its ``reference_id`` (``reference_id``: the 64-bit FNV-1a of ``ipc-schema/README.md``).

Every service is opened, or created, exactly as vservo's processes do: with the attribute
``vservo.schema_version`` and the same quality of service, so a client that starts first does
not break the plant. Units are SI (m, rad, s), pixels for image coordinates.
"""

from __future__ import annotations

import ctypes
import enum
import json
import math
import os
import struct
import time
from typing import Any, Optional

import iceoryx2 as iox2

SCHEMA_VERSION = 2
SCHEMA_ATTRIBUTE = "vservo.schema_version"
PREFIX_ENV = "VSERVO_PREFIX"
DEFAULT_PREFIX = "vservo"
ICEORYX2_CONFIG_ENV = "VSERVO_ICEORYX2_CONFIG"
SUBSCRIBERS_ENV = "VSERVO_MAX_SUBSCRIBERS"

N_JOINTS = 5
MAX_FEATURES = 8
MAX_S_CHANNELS = 2 * MAX_FEATURES
MAX_OBSTACLES = 32
EVENT_DETAIL_LEN = 160
RUN_TEXT_LEN = 96
MAX_SEGMENTS = 100_000
TICK_NS = 1_000_000

# quality of service (ipc-schema/src/conn.rs, `qos`): every process opens with these
HISTORY = 1
SUBSCRIBER_BUFFER = 16
MAX_PUBLISHERS = 4
MAX_SUBSCRIBERS = 16
SUBSCRIBERS_LIMIT = 256
MAX_NODES = 32
MAX_CLIENTS = 16
MAX_SERVERS = 2
INITIAL_SEGMENTS = 256

# every constant above, by its Rust name (the layout test compares each with Rust's)
CONSTANTS = {
    k: globals()[k]
    for k in (
        "SCHEMA_VERSION",
        "N_JOINTS",
        "MAX_FEATURES",
        "MAX_S_CHANNELS",
        "MAX_OBSTACLES",
        "EVENT_DETAIL_LEN",
        "RUN_TEXT_LEN",
        "MAX_SEGMENTS",
        "TICK_NS",
        "HISTORY",
        "SUBSCRIBER_BUFFER",
        "MAX_PUBLISHERS",
        "MAX_SUBSCRIBERS",
        "SUBSCRIBERS_LIMIT",
        "MAX_NODES",
        "MAX_CLIENTS",
        "MAX_SERVERS",
        "INITIAL_SEGMENTS",
    )
}


class PlantFlags(enum.IntFlag):
    """`plant_flags` bits of `JointState.flags` and `PlantStatus.flags`."""

    WAITING = 1 << 0
    HOLDING = 1 << 1
    WATCHDOG_HOLD = 1 << 2
    COLLISION = 1 << 3
    AT_STOP = 1 << 4
    COMMAND_REJECTED = 1 << 5
    NO_FEATURES = 1 << 6


class Injected(enum.IntFlag):
    """`injected` bits of `PlantStatus.active_faults`."""

    FREEZE_CAMERA = 1 << 0
    DROP_FEATURES = 1 << 1
    NAN_FEATURES = 1 << 2
    UNPLANNED_BOX = 1 << 3


class ReferenceFlags(enum.IntFlag):
    """`reference_flags` bits of `ReferenceHeader.flags`."""

    HAS_Q = 1 << 0
    REGULATION_ONLY = 1 << 1


class WireEnum(enum.IntEnum):
    """A wire enum: a raw u32; `parse` maps a value this module does not know to `None`."""

    @classmethod
    def parse(cls, raw: int) -> Optional["WireEnum"]:
        try:
            return cls(raw)
        except ValueError:
            return None


class FeatureState(WireEnum):
    Visible = 1
    Outside = 2
    Occluded = 3
    Behind = 4


class CommandMode(WireEnum):
    Track = 1
    Hold = 2
    Tick = 3


class ClockMode(WireEnum):
    Realtime = 1
    Lockstep = 2


class PlantState(WireEnum):
    Waiting = 1
    Tracking = 2
    Holding = 3
    WatchdogHold = 4
    CollisionStop = 5


class ControllerState(WireEnum):
    Idle = 1
    Ready = 2
    Tracking = 3
    Regulating = 4
    Converged = 5
    Stopped = 6
    Fault = 7


class FaultCode(WireEnum):
    # the comment of each value is in vservo_ipc.h
    None_ = 0
    Watchdog = 1
    Collision = 2
    NanCommand = 3
    CommandOutsideLimits = 4
    InvalidCommandMode = 5
    NanFeatures = 6
    StaleFeatures = 7
    LostFeatures = 8
    FeatureOutside = 9
    FeatureOccluded = 10
    NanJointState = 11
    StaleJointState = 12
    JointLimit = 13
    InvalidReference = 14
    Internal = 15
    WouldCollide = 16
    Numerical = 17


class ControlKind(WireEnum):
    Status = 1
    LoadReference = 2
    Start = 3
    Stop = 4
    ClearFault = 5


class ControlResult(WireEnum):
    Ok = 1
    Error = 2


class ControlError(WireEnum):
    None_ = 0
    SchemaMismatch = 1
    InvalidReference = 2
    Busy = 3
    NoReference = 4
    InFault = 5
    UnknownRequest = 6
    Internal = 7
    NotAtStart = 8
    NotReady = 9


class FaultKind(WireEnum):
    FreezeCamera = 1
    DropFeatures = 2
    NanFeatures = 3
    UnplannedBox = 4


class PlantControlKind(WireEnum):
    Status = 1
    InjectFault = 2
    ResetCollision = 3


# every wire enum, by its Rust name (the layout test compares each value with Rust's)
ENUMS = {
    e.__name__: e
    for e in (
        FeatureState,
        CommandMode,
        ClockMode,
        PlantState,
        ControllerState,
        FaultCode,
        ControlKind,
        ControlResult,
        ControlError,
        FaultKind,
        PlantControlKind,
    )
}


def enum_name(e: enum.Enum) -> str:
    """The Rust variant's name (`None_` is Rust's `None`)."""
    return e.name.rstrip("_")


class Message(ctypes.Structure):
    """A `#[repr(C)]` wire struct; `type_name()` is the Rust `type_name` iceoryx2 compares."""

    _type_name = ""

    @classmethod
    def type_name(cls) -> str:
        return cls._type_name

    def to_dict(self) -> dict:
        """The fields as plain Python values (arrays as lists, nested structs as dicts)."""
        return {name: _plain(getattr(self, name)) for name, _ in self._fields_}


def _plain(v: Any) -> Any:
    if isinstance(v, Message):
        return v.to_dict()
    if isinstance(v, ctypes.Array):
        return [_plain(x) for x in v]
    return v


def _tn(name: str) -> str:
    return f"vservo/{name}/v{SCHEMA_VERSION}"


u32, i32, u64, i64, f64, u8 = (
    ctypes.c_uint32,
    ctypes.c_int32,
    ctypes.c_uint64,
    ctypes.c_int64,
    ctypes.c_double,
    ctypes.c_uint8,
)


class Header(Message):
    _type_name = _tn("Header")
    _fields_ = [
        ("schema_version", u32),
        ("reserved", u32),
        ("seq", u64),
        ("tick", u64),
        ("time_ns", u64),
        ("sent_ns", u64),
    ]


class JointState(Message):
    """`<prefix>/plant/joint_state`: joint encoders (rad) and velocities (rad/s)."""

    _type_name = _tn("JointState")
    _fields_ = [
        ("header", Header),
        ("q", f64 * N_JOINTS),
        ("qdot", f64 * N_JOINTS),
        ("flags", u32),
        ("at_stop", u32),
    ]


class Feature(Message):
    _type_name = _tn("Feature")
    _fields_ = [("u", f64), ("v", f64), ("state", u32), ("reserved", u32)]


class CameraFeatures(Message):
    """`<prefix>/plant/features`: the latest delivered camera frame (px)."""

    _type_name = _tn("CameraFeatures")
    _fields_ = [
        ("header", Header),
        ("frame", u64),
        ("capture_ns", u64),
        ("n", u32),
        ("reserved", u32),
        ("features", Feature * MAX_FEATURES),
    ]


class JointCommand(Message):
    _type_name = _tn("JointCommand")
    _fields_ = [
        ("header", Header),
        ("mode", u32),
        ("reserved", u32),
        ("q", f64 * N_JOINTS),
        ("qdot", f64 * N_JOINTS),
    ]


class PlantCounters(Message):
    _type_name = _tn("PlantCounters")
    _fields_ = [
        (n, u64)
        for n in (
            "ticks",
            "commands_received",
            "commands_applied",
            "rejected_nan",
            "rejected_limits",
            "rejected_invalid",
            "stale_commands",
            "seq_gaps",
            "watchdog_trips",
            "collisions",
            "frames",
            "late_ticks",
            "retransmits",
        )
    ]


class PlantStatus(Message):
    _type_name = _tn("PlantStatus")
    _fields_ = [
        ("header", Header),
        ("state", u32),
        ("fault", u32),
        ("clock", u32),
        ("flags", u32),
        ("active_faults", u32),
        ("contact_link", i32),
        ("contact_obstacle", i32),
        ("reserved", u32),
        ("seed", u64),
        ("counters", PlantCounters),
    ]


class ControllerStatus(Message):
    _type_name = _tn("ControllerStatus")
    _fields_ = [
        ("header", Header),
        ("state", u32),
        ("fault", u32),
        ("reference_id", u64),
        ("runs", u64),
        ("cycles", u64),
        ("deadline_misses", u64),
        ("faults", u64),
        ("stale_features", u64),
        ("lost_features", u64),
        ("nan_inputs", u64),
        ("log_dropped", u64),
        ("t_ref_s", f64),
        ("error_norm_px", f64),
        ("last_compute_ns", u64),
        ("max_lateness_ns", u64),
    ]


class ReferenceHeader(Message):
    _type_name = _tn("ReferenceHeader")
    _fields_ = [
        ("reference_id", u64),
        ("n_features", u32),
        ("n_segments", u32),
        ("flags", u32),
        ("reserved", u32),
        ("duration_s", f64),
        ("intrinsics_px", f64 * 4),
        ("d_star_m", f64),
        ("s_initial_px", f64 * MAX_S_CHANNELS),
        ("s_desired_px", f64 * MAX_S_CHANNELS),
        ("rho_desired", f64 * MAX_FEATURES),
        ("scenario", u8 * 64),
    ]


class ControlRequest(Message):
    _type_name = _tn("ControlRequest")
    _fields_ = [
        ("schema_version", u32),
        ("kind", u32),
        ("request_id", u64),
        ("reference", ReferenceHeader),
    ]


class FaultInjection(Message):
    _type_name = _tn("FaultInjection")
    _fields_ = [
        ("kind", u32),
        ("reserved", u32),
        ("at_s", f64),
        ("ticks", u64),
        ("box_center_m", f64 * 3),
        ("box_half_extents_m", f64 * 3),
        ("box_rpy_rad", f64 * 3),
    ]


class PlantControlRequest(Message):
    _type_name = _tn("PlantControlRequest")
    _fields_ = [
        ("schema_version", u32),
        ("kind", u32),
        ("request_id", u64),
        ("fault", FaultInjection),
    ]


_RESPONSE_FIELDS = [
    ("schema_version", u32),
    ("result", u32),
    ("error", u32),
    ("reserved", u32),
    ("request_id", u64),
    ("message", u8 * 128),
]


class ControlResponse(Message):
    _type_name = _tn("ControlResponse")
    _fields_ = _RESPONSE_FIELDS + [("status", ControllerStatus)]


class PlantControlResponse(Message):
    _type_name = _tn("PlantControlResponse")
    _fields_ = _RESPONSE_FIELDS + [("status", PlantStatus)]


class ReferenceSegment(Message):
    """One cubic segment: every channel is `[A, B, C, D]`, `A tau^3 + B tau^2 + C tau + D`."""

    _type_name = _tn("ReferenceSegment")
    _fields_ = [
        ("t0_s", f64),
        ("t1_s", f64),
        ("s", (f64 * 4) * MAX_S_CHANNELS),
        ("rho", (f64 * 4) * MAX_FEATURES),
        ("q", (f64 * 4) * N_JOINTS),
    ]


class CycleMessage(Message):
    """`<prefix>/daemon/cycle`: one control cycle of the active run."""

    _type_name = _tn("CycleMessage")
    _fields_ = [
        ("header", Header),
        ("log_time_ns", u64),
        ("run", u64),
        ("frame", u64),
        ("t_s", f64),
        ("t_ref_s", f64),
        ("dt_s", f64),
        ("age_s", f64),
        ("mode", u32),
        ("fault", u32),
        ("law", u32),
        ("cmd", u32),
        ("limited", u32),
        ("plant_state", u32),
        ("plant_flags", u32),
        ("n", u32),
        ("fs", u8 * MAX_FEATURES),
        ("s_px", (f64 * 2) * MAX_FEATURES),
        ("s_star_px", (f64 * 2) * MAX_FEATURES),
        ("s_star_dot_px_s", (f64 * 2) * MAX_FEATURES),
        ("e_px", (f64 * 2) * MAX_FEATURES),
        ("err_max_px", f64),
        ("err_norm_px", f64),
        ("twist", f64 * 6),
        ("twist_unrealised", f64 * 6),
        ("q", f64 * N_JOINTS),
        ("q_rel", f64 * N_JOINTS),
        ("q_cmd", f64 * N_JOINTS),
        ("qdot_cmd", f64 * N_JOINTS),
        ("clearance_m", f64),
        ("timing_valid", u32),
        ("miss", u32),
        ("late_ns", i64),
        ("period_ns", u64),
        ("compute_ns", u64),
        ("pose_valid", u32),
        ("reserved", u32),
        ("position", f64 * 3),
        ("orientation", f64 * 4),
    ]


class EventMessage(Message):
    _type_name = _tn("EventMessage")
    _fields_ = [
        ("header", Header),
        ("log_time_ns", u64),
        ("run", u64),
        ("cycle", u64),
        ("t_s", f64),
        ("kind", u32),
        ("reserved", u32),
        ("detail", u8 * EVENT_DETAIL_LEN),
    ]


class ObstacleBox(Message):
    _type_name = _tn("ObstacleBox")
    _fields_ = [
        ("center", f64 * 3),
        ("orientation", f64 * 4),
        ("half_extents", f64 * 3),
    ]


class RunMessage(Message):
    _type_name = _tn("RunMessage")
    _fields_ = [
        ("header", Header),
        ("start_unix_ns", u64),
        ("reference_id", u64),
        ("rate_hz", f64),
        ("joint_lower_rad", f64 * N_JOINTS),
        ("joint_upper_rad", f64 * N_JOINTS),
        ("n_obstacles", u32),
        ("n_obstacles_total", u32),
        ("obstacles", ObstacleBox * MAX_OBSTACLES),
        ("n_target", u32),
        ("reserved", u32),
        ("target_m", (f64 * 3) * MAX_FEATURES),
        ("run_id", u8 * RUN_TEXT_LEN),
        ("scenario", u8 * RUN_TEXT_LEN),
    ]


# every wire struct, by its Rust name (the layout test reads this)
STRUCTS = {
    c.__name__: c
    for c in (
        Header,
        JointState,
        Feature,
        CameraFeatures,
        JointCommand,
        PlantCounters,
        PlantStatus,
        ControllerStatus,
        ReferenceHeader,
        ControlRequest,
        FaultInjection,
        PlantControlRequest,
        ControlResponse,
        PlantControlResponse,
        ReferenceSegment,
        CycleMessage,
        EventMessage,
        ObstacleBox,
        RunMessage,
    )
}

# the publish-subscribe topics: message -> service suffix (`ipc_schema::service`)
TOPICS = {
    JointState: "plant/joint_state",
    CameraFeatures: "plant/features",
    PlantStatus: "plant/status",
    JointCommand: "daemon/command",
    ControllerStatus: "daemon/status",
    CycleMessage: "daemon/cycle",
    EventMessage: "daemon/event",
    RunMessage: "daemon/run",
}
DAEMON_CONTROL = "daemon/control"
PLANT_CONTROL = "plant/control"


def layouts() -> dict:
    """Every struct's size, alignment and field offsets (what the layout test compares)."""
    return {
        name: {
            "size": ctypes.sizeof(c),
            "align": ctypes.alignment(c),
            "fields": {f: getattr(c, f).offset for f, _ in c._fields_},
        }
        for name, c in STRUCTS.items()
    }


def text(field: ctypes.Array) -> str:
    """A NUL-padded UTF-8 field (invalid UTF-8 replaced)."""
    raw = bytes(field)
    return raw.split(b"\0", 1)[0].decode("utf-8", "replace")


def write_text(field: ctypes.Array, value: str) -> None:
    """Writes `value` NUL-padded, truncated on a UTF-8 character boundary."""
    raw = value.encode("utf-8")[: len(field)]
    raw = raw.decode("utf-8", "ignore").encode("utf-8")
    ctypes.memset(ctypes.addressof(field), 0, len(field))
    ctypes.memmove(ctypes.addressof(field), raw, len(raw))


class VservoError(RuntimeError):
    """A request that failed, or a service opened by an incompatible peer."""


# --- the reference ------------------------------------------------------------------------

_FNV_OFFSET = 0xCBF29CE484222325
_FNV_PRIME = 0x100000001B3
_MASK = (1 << 64) - 1


def _fnv(h: int, data: bytes) -> int:
    for b in data:
        h = ((h ^ b) * _FNV_PRIME) & _MASK
    return h


def reference_id(header: ReferenceHeader, segments) -> int:
    """The 64-bit FNV-1a `reference_id` of `ipc-schema/README.md` (every field but the id).

    The segments' bytes are hashed as they lie in memory: `ReferenceSegment` is exactly
    `t0_s`, `t1_s` and its 16 + 8 + 5 channels of 4 f64, in that order, without padding.
    """
    h = _FNV_OFFSET
    h = _fnv(h, struct.pack("<3Q", header.n_features, header.n_segments, header.flags))
    floats = [header.duration_s, *header.intrinsics_px, header.d_star_m]
    floats += [*header.s_initial_px, *header.s_desired_px, *header.rho_desired]
    h = _fnv(h, struct.pack(f"<{len(floats)}d", *floats))
    h = _fnv(h, bytes(header.scenario))
    return _fnv(h, ctypes.string_at(ctypes.addressof(segments), ctypes.sizeof(segments))) if len(segments) else h


def _finite(what: str, x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise VservoError(f"reference: {what} = {x!r}: expected a finite number")
    return float(x)


def load_reference_json(path: str) -> tuple[ReferenceHeader, ctypes.Array]:
    """A planner `reference.json` as the wire's header and segments, with its id.

    Channel `i < 2n` of a segment's `a`/`b`/`c`/`d` is `s[i]`, channel `2n + j` is `rho[j]`
    (the joint path is not sent: `HAS_Q` is clear). The daemon validates the rest.
    """
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size > 512 * 1024 * 1024:
            raise VservoError(f"{path}: {size} bytes, more than a reference file may have")
        r = json.load(f)
    n = len(r.get("s_init_px", []))
    if not 1 <= n <= MAX_FEATURES:
        raise VservoError(f"{path}: {n} features, expected 1..={MAX_FEATURES}")
    segs = [] if r.get("regulation_only") else r.get("segments", [])
    if len(segs) > MAX_SEGMENTS:
        raise VservoError(f"{path}: {len(segs)} segments, at most {MAX_SEGMENTS}")
    h = ReferenceHeader()
    h.n_features = n
    h.n_segments = len(segs)
    h.flags = ReferenceFlags.REGULATION_ONLY if r.get("regulation_only") else 0
    for k in range(4):
        h.intrinsics_px[k] = _finite("estimated_intrinsics", r["estimated_intrinsics"][k])
    h.d_star_m = _finite("d_star_m", r["d_star_m"])
    for j in range(n):
        for a in range(2):
            h.s_initial_px[2 * j + a] = _finite("s_init_px", r["s_init_px"][j][a])
            h.s_desired_px[2 * j + a] = _finite("s_desired_px", r["s_desired_px"][j][a])
        h.rho_desired[j] = _finite("rho_desired", r["rho_desired"][j])
    write_text(h.scenario, str(r.get("scenario", "")))
    out = (ReferenceSegment * len(segs))()
    for k, s in enumerate(segs):
        seg = out[k]
        seg.t0_s = _finite("t0", s["t0"])
        seg.t1_s = _finite("t1", s["t1"])
        coeffs = [s["a"], s["b"], s["c"], s["d"]]
        if any(len(c) != 3 * n for c in coeffs):
            raise VservoError(f"{path}: segment {k} has not {3 * n} components")
        for i in range(3 * n):
            row = seg.s[i] if i < 2 * n else seg.rho[i - 2 * n]
            for p in range(4):
                row[p] = _finite(f"segment {k}", coeffs[p][i])
    h.duration_s = out[len(segs) - 1].t1_s if len(segs) else 0.0
    h.reference_id = reference_id(h, out)
    return h, out


# --- services -------------------------------------------------------------------------------


def prefix_from(p: Optional[str] = None) -> str:
    """`p`, else `$VSERVO_PREFIX`, else `vservo`."""
    return p or os.environ.get(PREFIX_ENV) or DEFAULT_PREFIX


def subscribers() -> int:
    """Subscribers per topic: `$VSERVO_MAX_SUBSCRIBERS` in [1, 256], else 16."""
    v = os.environ.get(SUBSCRIBERS_ENV)
    if v is None:
        return MAX_SUBSCRIBERS
    try:
        n = int(v.strip())
    except ValueError:
        n = 0
    if not 1 <= n <= SUBSCRIBERS_LIMIT:
        raise VservoError(f"{SUBSCRIBERS_ENV}={v!r}: expected a count in [1, {SUBSCRIBERS_LIMIT}]")
    return n


def nodes(subscribers: int) -> int:
    """Nodes per topic service for `subscribers` subscribers (`qos::nodes`)."""
    return max(MAX_NODES, subscribers + 16)


def _verifier() -> Any:
    return iox2.AttributeVerifier.new().require(
        iox2.AttributeKey.new(SCHEMA_ATTRIBUTE), iox2.AttributeValue.new(str(SCHEMA_VERSION))
    )


class Client:
    """A node on one vservo prefix, with the config vservo's processes use."""

    def __init__(self, prefix: Optional[str] = None, name: str = "vservo-python") -> None:
        self.prefix = prefix_from(prefix)
        b = iox2.NodeBuilder.new().name(iox2.NodeName.new(f"{name}@{self.prefix}"))
        b = b.signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        path = os.environ.get(ICEORYX2_CONFIG_ENV)
        if path:
            if not os.path.isfile(path):
                raise VservoError(f"{ICEORYX2_CONFIG_ENV}={path}: no such file")
            b = b.config(iox2.config.from_file(iox2.FilePath.new(path)))
        self.node = b.create(iox2.ServiceType.Ipc)

    def service_name(self, suffix: str) -> Any:
        return iox2.ServiceName.new(f"{self.prefix}/{suffix}")

    def subscriber(self, msg: type) -> "Subscriber":
        """A subscriber of `msg`'s topic (`TOPICS`), created with vservo's QoS if absent."""
        suffix = TOPICS[msg]
        n = subscribers()
        try:
            service = (
                self.node.service_builder(self.service_name(suffix))
                .publish_subscribe(msg)
                .history_size(HISTORY)
                .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
                .enable_safe_overflow(True)
                .max_publishers(MAX_PUBLISHERS)
                .max_subscribers(n)
                .max_nodes(nodes(n))
                .open_or_create_with_attributes(_verifier())
            )
        except Exception as e:  # iceoryx2 raises its own error types
            raise VservoError(f"open {self.prefix}/{suffix}: {e!r}: {_hint()}") from e
        return Subscriber(msg, service.subscriber_builder().buffer_size(SUBSCRIBER_BUFFER).create())

    def daemon_control(self) -> "DaemonControl":
        """The daemon's control service (`<prefix>/daemon/control`)."""
        name = f"{self.prefix}/{DAEMON_CONTROL}"
        try:
            service = (
                self.node.service_builder(self.service_name(DAEMON_CONTROL))
                .request_response(iox2.Slice[ReferenceSegment], ControlResponse)
                .request_header(ControlRequest)
                .max_clients(MAX_CLIENTS)
                .max_servers(MAX_SERVERS)
                .max_nodes(MAX_NODES)
                .open_or_create_with_attributes(_verifier())
            )
        except Exception as e:
            raise VservoError(f"open {name}: {e!r}: {_hint()}") from e
        port = (
            service.client_builder()
            .initial_max_slice_len(INITIAL_SEGMENTS)
            .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)
            .create()
        )
        return DaemonControl(self, service, port, name)


def _hint() -> str:
    return (
        f"a service of another schema version or QoS (this module speaks v{SCHEMA_VERSION}; "
        f"every process of a prefix must see the same {SUBSCRIBERS_ENV})"
    )


class Subscriber:
    """A subscriber of one topic; `receive()` copies the next message out of shared memory."""

    def __init__(self, msg: type, port: Any) -> None:
        self.msg = msg
        self.port = port

    def receive(self) -> Optional[Message]:
        sample = self.port.receive()
        if sample is None:
            return None
        out = self.msg()
        ctypes.memmove(ctypes.byref(out), sample.payload_ptr, ctypes.sizeof(self.msg))
        sample.delete()
        if out.header.schema_version != SCHEMA_VERSION:
            raise VservoError(
                f"{self.msg.__name__} of schema v{out.header.schema_version}, expected "
                f"v{SCHEMA_VERSION}"
            )
        return out


class Response:
    """A daemon's answer: `ok`, `error`, `message` and the daemon's `status` after it."""

    def __init__(self, r: ControlResponse) -> None:
        self.raw = r
        self.ok = r.result == ControlResult.Ok
        self.error = ControlError.parse(r.error)
        self.message = text(r.message)
        self.status = r.status

    @property
    def state(self) -> Optional[ControllerState]:
        return ControllerState.parse(self.status.state)

    def to_dict(self) -> dict:
        return {
            "ok": self.ok,
            "error": enum_name(self.error) if self.error is not None else self.raw.error,
            "message": self.message,
            "state": enum_name(self.state) if self.state is not None else self.status.state,
            "fault": self.status.fault,
            "reference_id": self.status.reference_id,
            "runs": self.status.runs,
            "cycles": self.status.cycles,
            "t_ref_s": self.status.t_ref_s,
            "error_norm_px": self.status.error_norm_px,
        }


class DaemonControl:
    """The daemon's control service: each call sends one request and waits for its answer."""

    def __init__(self, client: Client, service: Any, port: Any, name: str) -> None:
        self.client = client  # keeps the node alive as long as its ports
        self.service = service
        self.port = port
        self.name = name
        self._next_id = 1

    def wait_for_server(self, timeout_s: float) -> None:
        """Waits at most `timeout_s` for a daemon to serve the service (a request sent before
        one does is lost: iceoryx2 delivers it only to the servers connected at that moment)."""
        deadline = time.monotonic() + timeout_s
        while self.service.dynamic_config.number_of_servers == 0:
            if time.monotonic() > deadline:
                raise VservoError(f"{self.name}: no daemon serves it after {timeout_s} s")
            time.sleep(0.01)

    def request(self, kind: ControlKind, reference=None, timeout_s: float = 5.0) -> Response:
        """Sends `kind` (with `reference = (header, segments)` for LoadReference) and waits
        at most `timeout_s` for the answer."""
        header, segments = reference if reference is not None else (ReferenceHeader(), [])
        rid = self._next_id
        self._next_id += 1
        # a zero-length slice is not always loanable: send one ignored segment instead
        req = self.port.loan_slice_uninit(max(1, len(segments)))
        h = req.user_header().contents
        h.schema_version = SCHEMA_VERSION
        h.kind = int(kind)
        h.request_id = rid
        h.reference = header
        size = ctypes.sizeof(ReferenceSegment)
        if len(segments):
            ctypes.memmove(req.payload_ptr, ctypes.addressof(segments), size * len(segments))
        else:
            ctypes.memset(req.payload_ptr, 0, size)
        pending = req.assume_init().send()
        if pending.number_of_server_connections == 0:
            pending.delete()
            raise VservoError(f"{self.name}: no daemon serves it (start vservo-daemon, or wait_for_server)")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            resp = pending.receive()
            if resp is not None:
                out = ControlResponse()
                ctypes.memmove(ctypes.byref(out), resp.payload_ptr, ctypes.sizeof(out))
                resp.delete()
                if out.request_id == rid:
                    pending.delete()
                    return Response(out)
            else:
                time.sleep(0.001)
        pending.delete()
        raise VservoError(f"{self.name}: no answer to {kind.name} in {timeout_s} s (is the daemon running?)")

    def status(self, timeout_s: float = 5.0) -> Response:
        return self.request(ControlKind.Status, timeout_s=timeout_s)

    def load_reference(self, reference, timeout_s: float = 10.0) -> Response:
        return self.request(ControlKind.LoadReference, reference, timeout_s)

    def start(self, timeout_s: float = 5.0) -> Response:
        return self.request(ControlKind.Start, timeout_s=timeout_s)

    def stop(self, timeout_s: float = 5.0) -> Response:
        return self.request(ControlKind.Stop, timeout_s=timeout_s)

    def clear_fault(self, timeout_s: float = 5.0) -> Response:
        return self.request(ControlKind.ClearFault, timeout_s=timeout_s)
