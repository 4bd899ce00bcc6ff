"""ROS 2 message definitions (``ros2msg`` schema text, as ``ros2 bag record`` stores them)."""

SEP = "=" * 80 + "\n"
HEADER = """builtin_interfaces/Time stamp
string frame_id
"""
TIME = """int32 sec
uint32 nanosec
"""


def _dep(name: str, text: str) -> str:
    return SEP + f"MSG: {name}\n" + text


POSE_STAMPED = (
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n"
    + _dep("std_msgs/Header", HEADER)
    + _dep("builtin_interfaces/Time", TIME)
    + _dep("geometry_msgs/Pose", "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n")
    + _dep("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n")
    + _dep("geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n")
)
COMPRESSED_IMAGE = (
    "std_msgs/Header header\nstring format\nuint8[] data\n"
    + _dep("std_msgs/Header", HEADER)
    + _dep("builtin_interfaces/Time", TIME)
)
IMAGE = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n"
    + _dep("std_msgs/Header", HEADER)
    + _dep("builtin_interfaces/Time", TIME)
)
STRING = "string data\n"


def header(t_ns: int, frame_id: str) -> dict:
    return {"stamp": {"sec": int(t_ns // 1_000_000_000), "nanosec": int(t_ns % 1_000_000_000)}, "frame_id": frame_id}
