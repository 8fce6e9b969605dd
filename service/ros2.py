"""ROS 2 output through rmw_zenoh's conventions: LaserScan on ``/scan``, MarkerArray on ``/lines``.

With rmw_zenoh (ROS 2 Jazzy and later), ROS 2 nodes talk plain zenoh, so the service is seen by
``ros2 topic``, RViz and every other node without ROS installed here. :class:`Ros2Output` does what
an rmw_zenoh publisher does on an already open zenoh session:

- declares the liveliness tokens of one node and its two publishers (the ROS graph)::

      @ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<ns>/<node>
      @ros2_lv/<domain>/<zid>/<nid>/<eid>/MP/<enclave>/<ns>/<node>/<topic>/<dds type>/<hash>/<qos>

  with every ``/`` inside a name replaced by ``%`` (root namespace ``%``, ``/scan`` -> ``%scan``);
- puts CDR payloads (with their 4-byte encapsulation header, no zenoh encoding) on
  ``<domain>/<topic without leading '/'>/<pkg>::msg::dds_::<Name>_/RIHS01_<sha256>`` with
  congestion control DROP (a stalled ROS subscriber never blocks the acquisition thread);
- attaches to every sample the 33 bytes rmw_zenoh subscribers require (they drop samples without
  it): ``struct.pack("<qqB", seq, timestamp_ns, 16) + gid``, the ``zenoh.ext`` serialization of
  ``(int64 seq, int64 source timestamp ns, uint8[16] publisher gid)``.

Messages (serialized by rosbags, the ``[ros2]`` extra):

- ``sensor_msgs/msg/LaserScan``: ``header.stamp`` = ``scan.scan_time`` (the first beam),
  ``header.frame_id`` = the configured frame, ``angle_min/max/increment`` (rad),
  ``time_increment`` (s), ``scan_time`` = ``scan.scan_period`` (s), ``range_min/max`` (m),
  ``ranges`` (m, float32) and ``intensities`` (empty when the scan has none). A beam without an
  echo (NaN in :class:`~driver.scan.Scan`) is sent as ``+inf``: REP 117 reserves ``+Inf`` for "no
  return within range", which is what the LMS100's 0 means; NaN would mean "measurement error".
- ``visualization_msgs/msg/MarkerArray``: a ``DELETEALL`` marker first (so lines of the previous
  scan vanish in RViz), then, if there are lines, one ``LINE_LIST`` marker (ns ``lines``, id 0)
  whose points are the segments' ``start``/``end`` pairs in the sensor frame (z = 0), same stamp
  and frame as the scan.

The GID of each publisher is the first 16 bytes of BLAKE2b over its liveliness key: deterministic
and unique per key like rmw_zenoh's (which uses XXH3-128, not available in the standard library);
ROS tools treat GIDs as opaque identifiers.

QoS announced: ``/scan`` SensorDataQoS (best effort, volatile, keep last 5: ``2::,5:,:,:,,``),
``/lines`` reliable, volatile, keep last 10 (``::,10:,:,:,,``). In zenoh every publisher matches
every subscriber whatever the QoS, so RViz's defaults work for both.

:class:`Ros2Output` is a :class:`service.output.Output`; its ``close()`` leaves the session open
(the caller owns it). Config: ``[ros2]`` in ``scanseg serve --config`` -> :class:`Ros2Config`.
"""

from __future__ import annotations

import hashlib
import math
import re
import struct
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from driver.scan import Scan
from scanseg.errors import ConfigError

if TYPE_CHECKING:
    import zenoh

    from segmenter.line import Line

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
LINES_TYPE = "visualization_msgs/msg/MarkerArray"

#: SensorDataQoS (best effort, volatile, keep last 5) in rmw_zenoh's liveliness-token form.
SENSOR_DATA_QOS = "2::,5:,:,:,,"
#: Reliable, volatile, keep last 10 (the rclcpp default for a depth-10 publisher).
DEFAULT_QOS_DEPTH_10 = "::,10:,:,:,,"

#: Distros whose rmw_zenoh puts a RIHS01 type hash into keys and tokens.
RIHS01_DISTROS = ("jazzy", "kilted", "rolling")
#: rmw_zenoh on Humble has no type hashes; third parties report this placeholder (not verified).
NO_HASH_DISTROS = ("humble",)
NO_TYPE_HASH = "TypeHashNotSupported"

GID_SIZE = 16

_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_ROS2_EXTRA_HINT = "install the ROS 2 extra: pip install 'scanseg[ros2]'"


# --- configuration --------------------------------------------------------------------------


@dataclass(frozen=True)
class Ros2Config:
    """Settings of the ROS 2 output (``[ros2]`` table of the serve config).

    ``node`` and ``namespace`` name the ROS node (``/`` is the root namespace); ``scan_topic`` /
    ``lines_topic`` are absolute (``/scan``) or relative to the namespace (``scan``); ``domain``
    is the ROS domain id (``ROS_DOMAIN_ID``); ``frame_id`` the TF frame of the sensor;
    ``line_width`` the LINE_LIST width in m; ``distro`` picks the key format (``humble`` has no
    type hash).
    """

    node: str = "scanseg"
    namespace: str = "/"
    domain: int = 0
    frame_id: str = "laser"
    scan_topic: str = "/scan"
    lines_topic: str = "/lines"
    line_width: float = 0.03
    distro: str = "jazzy"
    enclave: str = "/"

    def __post_init__(self) -> None:
        if not isinstance(self.node, str) or not _NAME_RE.fullmatch(self.node):
            raise ConfigError(
                f"ros2 node name {self.node!r} is not a valid ROS name "
                "(letters, digits, '_', not starting with a digit)"
            )
        _check_namespace(self.namespace, "ros2 namespace")
        _check_namespace(self.enclave, "ros2 enclave")
        if isinstance(self.domain, bool) or not isinstance(self.domain, int):
            raise ConfigError(f"ros2 domain must be an integer, got {self.domain!r}")
        if not 0 <= self.domain <= 232:
            raise ConfigError(f"ros2 domain {self.domain} is outside 0..232 (ROS_DOMAIN_ID)")
        if not isinstance(self.frame_id, str) or not self.frame_id or " " in self.frame_id:
            raise ConfigError(f"ros2 frame_id {self.frame_id!r} must be a non-empty word")
        # resolving checks both topic names (scan_topic first), as the comparison needs them
        if self.resolved_scan_topic == self.resolved_lines_topic:
            raise ConfigError(
                f"ros2 scan_topic and lines_topic are both {self.resolved_scan_topic}"
            )
        if not isinstance(self.line_width, int | float) or not 0 < self.line_width < 10:
            raise ConfigError(f"ros2 line_width {self.line_width!r} must be in (0, 10) m")
        if self.distro not in RIHS01_DISTROS + NO_HASH_DISTROS:
            raise ConfigError(
                f"ros2 distro {self.distro!r} is not one of "
                f"{', '.join(RIHS01_DISTROS + NO_HASH_DISTROS)}"
            )

    @property
    def resolved_scan_topic(self) -> str:
        return resolve_topic(self.scan_topic, self.namespace, "scan_topic")

    @property
    def resolved_lines_topic(self) -> str:
        return resolve_topic(self.lines_topic, self.namespace, "lines_topic")

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any]) -> Ros2Config:
        """Build from a config table (e.g. TOML ``[ros2]``); unknown keys are a ConfigError."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ConfigError(
                f"unknown [ros2] key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        return cls(**dict(table))


def _check_namespace(ns: object, label: str) -> None:
    if not isinstance(ns, str) or not ns.startswith("/"):
        raise ConfigError(f"{label} {ns!r} must be absolute (start with '/')")
    if ns != "/" and not all(_NAME_RE.fullmatch(p) for p in ns[1:].split("/")):
        raise ConfigError(f"{label} {ns!r} is not a valid ROS namespace (e.g. / or /robot1)")


def resolve_topic(topic: str, namespace: str, label: str = "topic") -> str:
    """The fully qualified topic name: absolute names as they are, relative ones under ``ns``."""
    if not isinstance(topic, str) or not topic:
        raise ConfigError(f"ros2 {label} must be a non-empty string, got {topic!r}")
    parts = topic.lstrip("/").split("/")
    if topic.endswith("/") or not all(_NAME_RE.fullmatch(p) for p in parts):
        raise ConfigError(f"ros2 {label} {topic!r} is not a valid ROS topic name (e.g. /scan)")
    if topic.startswith("/"):
        return topic
    return (namespace.rstrip("/") + "/" + topic) if namespace != "/" else "/" + topic


# --- names: keys, tokens, gids (pure) -------------------------------------------------------


def mangle(name: str) -> str:
    """rmw_zenoh's form of a ROS name inside a liveliness token: every ``/`` becomes ``%``."""
    return name.replace("/", "%")


def dds_type_name(ros_type: str) -> str:
    """``sensor_msgs/msg/LaserScan`` -> ``sensor_msgs::msg::dds_::LaserScan_``."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def topic_key(domain: int, topic: str, ros_type: str, type_hash: str) -> str:
    """The data key expression of a fully qualified ``topic``."""
    return f"{domain}/{topic.strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


def gid_for(liveliness_key: str) -> bytes:
    """16 bytes identifying the entity, derived deterministically from its liveliness key."""
    return hashlib.blake2b(liveliness_key.encode(), digest_size=GID_SIZE).digest()


def attachment(seq: int, timestamp_ns: int, gid: bytes) -> bytes:
    """The 33-byte rmw_zenoh attachment: int64 seq, int64 source time (ns), 16-byte gid."""
    if len(gid) != GID_SIZE:
        raise ValueError(f"gid must be {GID_SIZE} bytes, got {len(gid)}")
    return struct.pack("<qqB", seq, timestamp_ns, GID_SIZE) + gid


@dataclass(frozen=True)
class PublisherNames:
    """What one publisher is declared with."""

    topic: str  # fully qualified ROS name, e.g. /scan
    ros_type: str  # e.g. sensor_msgs/msg/LaserScan
    key: str  # data key expression
    token: str  # liveliness token key
    gid: bytes  # 16 bytes


@dataclass(frozen=True)
class Ros2Names:
    """Every key expression of one :class:`Ros2Output` (pure function of config and zid)."""

    node_token: str
    scan: PublisherNames
    lines: PublisherNames


def ros2_names(
    config: Ros2Config, zid: str, type_hashes: Mapping[str, str], first_id: int = 0
) -> Ros2Names:
    """Keys and tokens for the node (id ``first_id``) and its publishers (the next two ids) in
    session ``zid``. Like rmw_zenoh, ids count entities within one session.

    ``type_hashes`` maps each ROS type to its ``RIHS01_<hex>`` hash (or the placeholder).
    """
    nid = str(first_id)
    head = f"@ros2_lv/{config.domain}/{zid}/{nid}"
    tail = f"{mangle(config.enclave)}/{mangle(config.namespace)}/{config.node}"
    node_token = f"{head}/{nid}/NN/{tail}"

    def publisher(eid: int, topic: str, ros_type: str, qos: str) -> PublisherNames:
        type_hash = type_hashes[ros_type]
        token = (
            f"{head}/{eid}/MP/{tail}/{mangle(topic)}/{dds_type_name(ros_type)}/{type_hash}/{qos}"
        )
        key = topic_key(config.domain, topic, ros_type, type_hash)
        return PublisherNames(topic, ros_type, key, token, gid_for(token))

    return Ros2Names(
        node_token=node_token,
        scan=publisher(first_id + 1, config.resolved_scan_topic, SCAN_TYPE, SENSOR_DATA_QOS),
        lines=publisher(
            first_id + 2, config.resolved_lines_topic, LINES_TYPE, DEFAULT_QOS_DEPTH_10
        ),
    )


# --- messages (pure, rosbags) ---------------------------------------------------------------


def load_typestore(distro: str = "jazzy") -> Any:
    """The rosbags typestore of ``distro``; ConfigError naming the ``[ros2]`` extra if missing."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise ConfigError(f"the ROS 2 output needs rosbags ({exc}); {_ROS2_EXTRA_HINT}") from exc
    store = {"humble": Stores.ROS2_HUMBLE, "kilted": Stores.ROS2_KILTED}.get(
        distro, Stores.ROS2_JAZZY
    )
    return get_typestore(store)


def split_stamp(t: float) -> tuple[int, int]:
    """Float seconds since the epoch -> ``(sec, nanosec)`` with ``0 <= nanosec < 1e9``."""
    if not math.isfinite(t):
        raise ValueError(f"time stamp {t!r} is not finite")
    sec, nsec = divmod(round(t * 1e9), 1_000_000_000)
    return int(sec), int(nsec)


class Ros2Encoder:
    """Builds and CDR-serializes the two messages; no I/O (rosbags does the CDR)."""

    def __init__(self, config: Ros2Config | None = None) -> None:
        self.config = config or Ros2Config()
        ts = load_typestore(self.config.distro)
        self._ts = ts
        t = ts.types
        self._Time = t["builtin_interfaces/msg/Time"]
        self._Duration = t["builtin_interfaces/msg/Duration"]
        self._Header = t["std_msgs/msg/Header"]
        self._LaserScan = t[SCAN_TYPE]
        self._MarkerArray = t[LINES_TYPE]
        self._Marker = t["visualization_msgs/msg/Marker"]
        self._Point = t["geometry_msgs/msg/Point"]
        self._pose = t["geometry_msgs/msg/Pose"](
            position=self._Point(x=0.0, y=0.0, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        self._scale = t["geometry_msgs/msg/Vector3"](x=float(self.config.line_width), y=0.0, z=0.0)
        self._color = t["std_msgs/msg/ColorRGBA"](r=1.0, g=0.2, b=0.2, a=1.0)
        self._no_color = t["std_msgs/msg/ColorRGBA"](r=0.0, g=0.0, b=0.0, a=0.0)
        self._texture = t["sensor_msgs/msg/CompressedImage"](
            header=self._header(0, 0, ""), format="", data=np.zeros(0, dtype=np.uint8)
        )
        self._mesh_file = t["visualization_msgs/msg/MeshFile"](
            filename="", data=np.zeros(0, dtype=np.uint8)
        )
        if self.config.distro in NO_HASH_DISTROS:
            self.type_hashes = {SCAN_TYPE: NO_TYPE_HASH, LINES_TYPE: NO_TYPE_HASH}
        else:
            self.type_hashes = {n: ts.hash_rihs01(n) for n in (SCAN_TYPE, LINES_TYPE)}

    def _header(self, sec: int, nsec: int, frame_id: str) -> Any:
        return self._Header(stamp=self._Time(sec=sec, nanosec=nsec), frame_id=frame_id)

    def laser_scan(self, scan: Scan) -> Any:
        """The rosbags ``sensor_msgs/msg/LaserScan`` of ``scan`` (NaN ranges -> +inf)."""
        ranges = np.asarray(scan.ranges, dtype=np.float32)
        if ranges.ndim != 1:
            raise ValueError(f"scan.ranges must be 1-D, got shape {ranges.shape}")
        ranges = np.where(np.isnan(ranges), np.float32(np.inf), ranges)
        if scan.intensities is None:
            intensities = np.zeros(0, dtype=np.float32)
        else:
            intensities = np.ascontiguousarray(scan.intensities, dtype=np.float32)
        return self._LaserScan(
            header=self._header(*split_stamp(scan.scan_time), self.config.frame_id),
            angle_min=float(scan.angle_min),
            angle_max=float(scan.angle_max),
            angle_increment=float(scan.angle_increment),
            time_increment=float(scan.time_increment),
            scan_time=float(scan.scan_period),
            range_min=float(scan.range_min),
            range_max=float(scan.range_max),
            ranges=ranges,
            intensities=intensities,
        )

    def _marker(self, header: Any, action: int, points: list[Any]) -> Any:
        """The one LINE_LIST marker (ns ``lines``, id 0) with ``action`` and ``points``."""
        M = self._Marker
        return M(
            header=header,
            ns="lines",
            id=0,
            type=M.LINE_LIST,
            action=action,
            pose=self._pose,
            scale=self._scale,
            color=self._color if points else self._no_color,
            lifetime=self._Duration(sec=0, nanosec=0),
            frame_locked=False,
            points=points,
            colors=[],
            texture_resource="",
            texture=self._texture,
            uv_coordinates=[],
            text="",
            mesh_resource="",
            mesh_file=self._mesh_file,
            mesh_use_embedded_materials=False,
        )

    def marker_array(self, scan: Scan, lines: Sequence[Line]) -> Any:
        """DELETEALL, then one LINE_LIST marker with 2 points per line (m, sensor frame)."""
        header = self._header(*split_stamp(scan.scan_time), self.config.frame_id)
        M = self._Marker
        markers = [self._marker(header, M.DELETEALL, [])]
        if lines:
            ends = [end for line in lines for end in (line.start, line.end)]
            points = [self._Point(x=float(x), y=float(y), z=0.0) for x, y in ends]
            markers.append(self._marker(header, M.ADD, points))
        return self._MarkerArray(markers=markers)

    def encode_scan(self, scan: Scan) -> bytes:
        """CDR (little endian, with header) of the LaserScan."""
        return bytes(self._ts.serialize_cdr(self.laser_scan(scan), SCAN_TYPE))

    def encode_lines(self, scan: Scan, lines: Sequence[Line]) -> bytes:
        """CDR (little endian, with header) of the MarkerArray."""
        return bytes(self._ts.serialize_cdr(self.marker_array(scan, lines), LINES_TYPE))


# --- the output (zenoh I/O) -----------------------------------------------------------------

_ids_lock = threading.Lock()
_next_ids: dict[str, int] = {}


def _allocate_ids(zid: str, n: int) -> int:
    """The first of ``n`` fresh entity ids in session ``zid`` (0, 3, 6, ... for n = 3)."""
    with _ids_lock:
        first = _next_ids.get(zid, 0)
        _next_ids[zid] = first + n
        return first


class Ros2Output:
    """Publishes scans and lines as an rmw_zenoh node would, on an open zenoh session.

    The session stays the caller's: :meth:`close` undeclares only what this object declared.
    Several outputs may share a session (one per sensor): each is its own ROS node with its own
    entity ids, so give each a distinct node name or namespace.
    """

    def __init__(self, session: zenoh.Session, config: Ros2Config | None = None) -> None:
        import zenoh

        self.config = config or Ros2Config()
        self._encoder = Ros2Encoder(self.config)
        self._session = session
        zid = str(session.zid())
        first_id = _allocate_ids(zid, 3)
        self.names = ros2_names(self.config, zid, self._encoder.type_hashes, first_id)
        self._closed = False
        liveliness = session.liveliness()
        drop = zenoh.CongestionControl.DROP
        self._tokens = [liveliness.declare_token(self.names.node_token)]
        self._scan_pub = session.declare_publisher(self.names.scan.key, congestion_control=drop)
        self._lines_pub = session.declare_publisher(self.names.lines.key, congestion_control=drop)
        self._tokens.append(liveliness.declare_token(self.names.scan.token))
        self._tokens.append(liveliness.declare_token(self.names.lines.token))

    def publish(self, scan: Scan, lines: Sequence[Line], seq: int) -> None:
        """Put one LaserScan and one MarkerArray (``seq`` goes into both attachments)."""
        if self._closed:
            raise RuntimeError("Ros2Output is closed")
        scan_cdr = self._encoder.encode_scan(scan)
        lines_cdr = self._encoder.encode_lines(scan, lines)
        now = time.time_ns()
        self._scan_pub.put(scan_cdr, attachment=attachment(seq, now, self.names.scan.gid))
        self._lines_pub.put(lines_cdr, attachment=attachment(seq, now, self.names.lines.gid))

    def close(self) -> None:
        """Undeclare the publishers and the liveliness tokens (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for entity in (*reversed(self._tokens), self._scan_pub, self._lines_pub):
            entity.undeclare()

    def __enter__(self) -> Ros2Output:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
