"""The wire: every key expression and message schema of NeedleGuide, and the Zenoh session helpers.

Owns: key expressions (:mod:`~app.bus.keys`), ROS 2 CDR payloads of the robot-facing CRTK keys
(:mod:`~app.bus.messages`, :mod:`~app.bus.cdr`), versioned JSON payloads of the ``needleguide/`` keys
(:mod:`~app.bus.schemas`), the decoder contract and its typed :class:`MessageRejected`
(:mod:`~app.bus.codec`, :mod:`~app.bus.errors`), per-key accept/reject counters, the data-freshness
watchdog, and opening sessions, publishers, subscribers, liveliness tokens and config queryables
(:mod:`~app.bus.session`). Nothing outside ``app/bus`` formats a key or builds a payload.

Imports zenoh only in :mod:`app.bus.session`; the rest is pure (keys, codecs, schemas, counters and the
watchdog are testable without a bus) and imports nothing from services, dashboard or api. Import
``app.bus.session`` explicitly where a bus is needed; ``import app.bus`` alone does not load zenoh.
"""

from app.bus.cdr import (
    EMPTY,
    JOINT_STATE,
    OPERATING_STATE,
    POSE_STAMPED,
    STATE_COMMAND,
    STRING_STAMPED,
    TWIST_STAMPED,
    WRENCH_STAMPED,
    CdrCodec,
)
from app.bus.codec import DEFAULT_CDR_MAX_BYTES, DEFAULT_JSON_MAX_BYTES, Codec
from app.bus.counters import KeyCounts, MessageCounters
from app.bus.errors import (
    BusError,
    BusTimeout,
    InvalidKeyError,
    InvalidMessage,
    InvalidRate,
    MessageRejected,
    RemoteError,
    SessionError,
)
from app.bus.keys import APP_ROOT, COMMAND_NAMES, SERVICE_NAMES, AppKeys, BusKeys, RobotKeys
from app.bus.messages import (
    EmptyMsg,
    JointStateMsg,
    OperatingStateMsg,
    PoseMsg,
    Stamp,
    StringStampedMsg,
    TwistMsg,
    WrenchMsg,
)
from app.bus.schemas import JsonCodec
from app.bus.watchdog import FreshnessMonitor, FreshnessWatchdog, StreamSpec

__all__ = [
    "APP_ROOT",
    "COMMAND_NAMES",
    "DEFAULT_CDR_MAX_BYTES",
    "DEFAULT_JSON_MAX_BYTES",
    "EMPTY",
    "JOINT_STATE",
    "OPERATING_STATE",
    "POSE_STAMPED",
    "SERVICE_NAMES",
    "STATE_COMMAND",
    "STRING_STAMPED",
    "TWIST_STAMPED",
    "WRENCH_STAMPED",
    "AppKeys",
    "BusError",
    "BusKeys",
    "BusTimeout",
    "CdrCodec",
    "Codec",
    "EmptyMsg",
    "FreshnessMonitor",
    "FreshnessWatchdog",
    "InvalidKeyError",
    "InvalidMessage",
    "InvalidRate",
    "JointStateMsg",
    "JsonCodec",
    "KeyCounts",
    "MessageCounters",
    "MessageRejected",
    "OperatingStateMsg",
    "PoseMsg",
    "RemoteError",
    "RobotKeys",
    "SessionError",
    "Stamp",
    "StreamSpec",
    "StringStampedMsg",
    "TwistMsg",
    "WrenchMsg",
]
