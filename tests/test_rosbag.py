"""ROS bags, made by the test with the rosbags library: read as they are (ROS 1 and
ROS 2), the estimates written back as a bag."""

import subprocess
import sys

import numpy as np
import pytest

from epahrs.data import rosbag, simulator
from epahrs.evaluation import metrics
from epahrs.symbolic import quaternion as quat


def write_imu_bag(path, ros1, n=600, rate=100.0, mag_every=4, extra_imu=False):
    """A still sensor turning slowly about z: IMU at ``rate``, the magnetometer (tesla) at
    a quarter of it (``mag_every``; 0: no magnetometer topic); returns the truth ``(t,
    gyr, acc, mag at the IMU times)``."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Header, Vec = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"], T["geometry_msgs/msg/Vector3"]
    t = 1700000000.0 + np.arange(n) / rate
    gyr = np.tile([0.0, 0.0, 0.2], (n, 1))
    q = [quat.from_euler(0.1, -0.05, 0.0)]
    for k in range(1, n):
        q.append(simulator.step(q[-1], gyr[k - 1], 1 / rate))  # q ⊗ exp(½ ω Δt)
    to_body = simulator.dcms(np.array(q))
    acc, mag = to_body @ [0.0, 0.0, 9.81], to_body @ [0.0, 2e-5, -4e-5]

    def header(tk):
        ns = int(round(tk * 1e9))
        return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="imu")

    if ros1:
        from rosbags.rosbag1 import Writer

        writer, ser = Writer(path), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer

        writer, ser = Writer(path, version=8), ts.serialize_cdr
    with writer:
        imu_c = writer.add_connection("/imu/data", rosbag.IMU, typestore=ts)
        mag_c = writer.add_connection("/imu/mag", rosbag.MAG, typestore=ts) if mag_every else None
        other = writer.add_connection("/imu2/data", rosbag.IMU, typestore=ts) if extra_imu else None
        for k in range(n):
            ns = int(round(t[k] * 1e9))
            msg = T[rosbag.IMU](header=header(t[k]), orientation=T["geometry_msgs/msg/Quaternion"](x=0, y=0, z=0, w=1),
                                orientation_covariance=np.zeros(9), angular_velocity=Vec(x=gyr[k, 0], y=gyr[k, 1],
                                                                                         z=gyr[k, 2]),
                                angular_velocity_covariance=np.zeros(9),
                                linear_acceleration=Vec(x=acc[k, 0], y=acc[k, 1], z=acc[k, 2]),
                                linear_acceleration_covariance=np.zeros(9))
            writer.write(imu_c, ns, ser(msg, rosbag.IMU))
            if other is not None:
                writer.write(other, ns, ser(msg, rosbag.IMU))
            if mag_c is not None and k % mag_every == 0:
                m = T[rosbag.MAG](header=header(t[k]), magnetic_field=Vec(x=mag[k, 0], y=mag[k, 1], z=mag[k, 2]),
                                  magnetic_field_covariance=np.zeros(9))
                writer.write(mag_c, ns, ser(m, rosbag.MAG))
    return t, gyr, acc, mag, np.array(q)


@pytest.mark.parametrize("ros1", [False, True])
def test_bag_is_read_as_it_is(tmp_path, ros1):
    path = tmp_path / ("imu.bag" if ros1 else "imu")
    t, gyr, acc, mag, _ = write_imu_bag(path, ros1)
    log = rosbag.read_bag(str(path))
    assert np.allclose(log.t, t) and np.allclose(log.gyr, gyr) and np.allclose(log.acc, acc)
    # the magnetometer interpolated between its messages (every 4th sample, the last at
    # sample 596): the field's direction within 0.01°, held after the last
    cos = np.sum(log.mag * mag, axis=1) / np.linalg.norm(log.mag, axis=1) / np.linalg.norm(mag, axis=1)
    angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert angle[:597].max() < 0.01 and np.allclose(log.mag[597:], log.mag[596])


def test_run_on_a_ros2_bag_writes_csv_and_a_bag(tmp_path):
    t, _, _, _, q_true = write_imu_bag(tmp_path / "imu", ros1=False)
    for out in ("est.csv", "est_bag"):
        # The bag's samples are instants: reading_lag 0 (the default takes them for means
        # over the interval, and turns them by half a sample's rotation, 0.057° here).
        res = subprocess.run([sys.executable, "-m", "epahrs.cli", "run", "--input", "imu", "--output", out,
                              "--param", "reading_lag=0"], cwd=tmp_path, capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
    est = np.loadtxt(tmp_path / "est.csv", delimiter=",", skiprows=1)
    assert est.shape == (len(t), 21)
    err = np.radians(metrics.error_angles(est[300:, 1:5], q_true[300:])[0])
    # TRIAD start, then tracking of noise-free samples (the heading's frame is the bag's
    # field): measured 3.6e-4°. The bound is 3× that; a frame or interpolation error in
    # the reader of even 0.1° exceeds it.
    assert np.degrees(max(err)) <= 1e-3
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "est_bag"]) as reader:
        by_type = {conn.msgtype: conn for conn in reader.connections}
        assert sorted(by_type) == sorted([rosbag.OUT, rosbag.IMU])
        msgs = {kind: [reader.deserialize(raw, kind) for _, _, raw in reader.messages([conn])]
                for kind, conn in by_type.items()}
    assert len(msgs[rosbag.OUT]) == len(msgs[rosbag.IMU]) == len(t)
    q_bag = np.array([[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z] for m in msgs[rosbag.OUT]])
    assert np.allclose(q_bag, est[:, 1:5], atol=1e-9)
    # The Imu topic: the input sample as it came, its orientation filled in (as
    # imu_filter_madgwick publishes it).
    imu = msgs[rosbag.IMU]
    q_imu = np.array([[m.orientation.w, m.orientation.x, m.orientation.y, m.orientation.z] for m in imu])
    acc_imu = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for m in imu])
    gyr_imu = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in imu])
    assert np.array_equal(q_imu, q_bag)
    log = rosbag.read_bag(str(tmp_path / "imu"))
    assert np.array_equal(acc_imu, log.acc) and np.array_equal(gyr_imu, log.gyr)
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in imu] == \
        [int(round(tk * 1e9)) for tk in log.t]


def test_ambiguous_topics_are_refused_and_chosen_with_topics(tmp_path):
    write_imu_bag(tmp_path / "two", ros1=False, extra_imu=True)
    with pytest.raises(ValueError, match="2 IMU topics.*--topics"):
        rosbag.read_bag(str(tmp_path / "two"))
    log = rosbag.read_bag(str(tmp_path / "two"), topics=("/imu2/data", None))
    assert len(log) == 600
    res = subprocess.run([sys.executable, "-m", "epahrs.cli", "run", "--input", "two", "--topics", "/nope,"],
                         cwd=tmp_path, capture_output=True, text=True)
    assert res.returncode == 2 and "no sensor_msgs/msg/Imu topic '/nope'" in res.stderr
