"""ROS 1 and ROS 2 bags: ``sensor_msgs/Imu`` plus ``sensor_msgs/MagneticField`` in,
``geometry_msgs/QuaternionStamped`` and ``sensor_msgs/Imu`` (with the orientation) topics
out (the ``rosbags`` library, no ROS install).

A ROS 1 bag is a ``.bag`` file; a ROS 2 bag a folder with ``metadata.yaml`` (or its
``.db3``/``.mcap`` file). The IMU's header stamps are the sample times; the
magnetometer, usually slower, is interpolated at them (held before its first and after
its last message). ``sensor_msgs/MagneticField`` is in tesla: only its direction is used.
A bag without a ``MagneticField`` topic is a log without a magnetometer.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .log import Log, check_log

IMU, MAG, OUT = "sensor_msgs/msg/Imu", "sensor_msgs/msg/MagneticField", "geometry_msgs/msg/QuaternionStamped"


def is_bag(path):
    """A ROS 1 bag file, or a ROS 2 bag (its folder or storage file)."""
    p = Path(path)
    return p.suffix in (".bag", ".db3", ".mcap") or (p.is_dir() and (p / "metadata.yaml").is_file())


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _bag_path(path):
    """AnyReader wants a ROS 2 bag's folder."""
    p = Path(path)
    return p.parent if p.suffix in (".db3", ".mcap") else p


def _stamp(msg):
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _choose(connections, msgtype, wanted, what, fname):
    """The one topic of ``msgtype`` (or the one named ``wanted``)."""
    found = sorted({c.topic for c in connections if c.msgtype == msgtype})
    if wanted is not None:
        if wanted not in found:
            raise ValueError(f"{fname}: no {msgtype} topic {wanted!r} (found: {', '.join(found) or 'none'})")
        return wanted
    if len(found) != 1:
        raise ValueError(f"{fname}: {len(found) or 'no'} {what} topics ({', '.join(found) or msgtype}); "
                         "choose with --topics IMU,MAG")
    return found[0]


def read_bag(path, topics=None, frame="ENU", strict_time=False):
    """A bag as a :class:`~.log.Log`; ``topics`` = ``(imu, mag)`` names, either ``None``
    to take the only topic of its type; ``strict_time`` as in ``log.check_log``."""
    from rosbags.highlevel import AnyReader

    fname = os.path.basename(os.path.normpath(path))
    imu_topic, mag_topic = topics or (None, None)
    try:
        reader = AnyReader([_bag_path(path)], default_typestore=_typestore())
        reader.open()
    except Exception as exc:  # rosbags raises its own error types for unreadable bags
        raise ValueError(f"{fname}: cannot read as a ROS bag ({exc})") from None
    try:
        imu_topic = _choose(reader.connections, IMU, imu_topic, "IMU", fname)
        if mag_topic is not None or any(c.msgtype == MAG for c in reader.connections):
            mag_topic = _choose(reader.connections, MAG, mag_topic, "magnetometer", fname)
        imu, mag = [], []
        conns = [c for c in reader.connections if c.topic in (imu_topic, mag_topic)]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == imu_topic:
                w, a = msg.angular_velocity, msg.linear_acceleration
                imu.append((_stamp(msg), w.x, w.y, w.z, a.x, a.y, a.z))
            else:
                m = msg.magnetic_field
                mag.append((_stamp(msg), m.x, m.y, m.z))
    except ValueError:
        raise
    except Exception as exc:  # a bag damaged past its index: rosbags' and its storage's own error types
        raise ValueError(f"{fname}: cannot read as a ROS bag ({type(exc).__name__}: {exc})") from None
    finally:
        reader.close()
    if len(imu) < 2 or (mag_topic is not None and not mag):
        raise ValueError(f"{fname}: {len(imu)} IMU and {len(mag)} magnetometer messages; need 2 and 1 at least")
    imu = np.array(sorted(imu))
    t = imu[:, 0]
    if mag_topic is None:  # no MagneticField topic: a log without a magnetometer (6D)
        mag_at = np.full((len(t), 3), np.nan)
    else:
        mag = np.array(sorted(mag))
        mag_at = np.column_stack([np.interp(t, mag[:, 0], mag[:, 1 + i]) for i in range(3)])
    name = Path(fname).stem
    return check_log(Log(name, t, imu[:, 1:4], imu[:, 4:7], mag_at, frame=frame), strict_time)


def write_bag(path, t, q, gyr=None, acc=None, frame_id="epahrs", topic="/epahrs/attitude", imu_topic="/epahrs/imu"):
    """The estimates ``q`` (N, 4; body → N, scalar first) at times ``t`` as a bag with a
    ``geometry_msgs/QuaternionStamped`` topic and, given the samples ``gyr`` and ``acc``
    (N, 3; rad/s, m/s²), a ``sensor_msgs/Imu`` topic: the sample with its orientation
    filled in, as ``imu_filter_madgwick`` publishes it (covariances zero: unknown). ROS 1
    for a ``.bag`` path, else ROS 2 (a folder). Written into a temporary sibling and
    renamed: nothing is left half-written."""
    import shutil
    import tempfile

    ts = _typestore()
    Stamped, Header, Time, Quaternion, Imu, Vector3 = (ts.types[k] for k in (
        OUT, "std_msgs/msg/Header", "builtin_interfaces/msg/Time", "geometry_msgs/msg/Quaternion", IMU,
        "geometry_msgs/msg/Vector3"))
    ros1 = str(path).endswith(".bag")
    if os.path.exists(path):
        raise ValueError(f"{path}: exists; a bag is written only to a new path")
    parent = os.path.dirname(os.path.abspath(path))
    tmp_dir = tempfile.mkdtemp(prefix=".epahrs_bag_", dir=parent)
    tmp = os.path.join(tmp_dir, "out.bag" if ros1 else "out")
    unknown = np.zeros(9)
    try:
        if ros1:
            from rosbags.rosbag1 import Writer

            writer, serialize = Writer(tmp), ts.serialize_ros1
        else:
            from rosbags.rosbag2 import Writer

            writer, serialize = Writer(tmp, version=8), ts.serialize_cdr
        with writer:
            conn = writer.add_connection(topic, OUT, typestore=ts)
            imu_conn = writer.add_connection(imu_topic, IMU, typestore=ts) if gyr is not None else None
            for k, (tk, qk) in enumerate(zip(t, q)):
                ns = int(round(float(tk) * 1e9))
                header = Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame_id)
                quat = Quaternion(x=float(qk[1]), y=float(qk[2]), z=float(qk[3]), w=float(qk[0]))
                writer.write(conn, ns, serialize(Stamped(header=header, quaternion=quat), OUT))
                if imu_conn is not None:
                    msg = Imu(header=header, orientation=quat, orientation_covariance=unknown,
                              angular_velocity=Vector3(*(float(v) for v in gyr[k])), angular_velocity_covariance=unknown,
                              linear_acceleration=Vector3(*(float(v) for v in acc[k])),
                              linear_acceleration_covariance=unknown)
                    writer.write(imu_conn, ns, serialize(msg, IMU))
        os.replace(tmp, path)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)
    return path
