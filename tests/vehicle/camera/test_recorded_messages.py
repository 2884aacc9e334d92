"""The pure conversions of vehicle/camera/recorded on arrays: image encodings, padded rows, byte
order, cut-short data, stamps off serialized bytes, PX4's NED/FRD, depth registration."""
import struct

import numpy as np
import pytest

from pipeline.geometry import CameraIntrinsics
from pipeline.pose_stream import quat_to_matrix
from vehicle.camera.recorded import RecordingError
from vehicle.camera.recorded.match import match_frame, register_depth
from vehicle.camera.recorded.messages import colour_from_image, depth_from_image, px4_odometry_sample
from vehicle.camera.recorded.rosbag import raw_stamp_s


def test_colour_encodings_and_padded_rows():
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    padded = np.zeros((2, 12), np.uint8)                 # step 12 > 9: rows padded
    padded[:, :9] = rgb.reshape(2, 9)
    assert np.array_equal(colour_from_image("rgb8", 2, 3, 12, padded.tobytes()), rgb)
    assert np.array_equal(colour_from_image("bgr8", 2, 3, 9, rgb[:, :, ::-1].tobytes()), rgb)
    rgba = np.concatenate([rgb, np.full((2, 3, 1), 255, np.uint8)], axis=2)
    assert np.array_equal(colour_from_image("rgba8", 2, 3, 12, rgba.tobytes()), rgb)
    mono = colour_from_image("mono8", 2, 3, 3, rgb[:, :, 0].tobytes())
    assert mono.shape == (2, 3, 3) and np.array_equal(mono[:, :, 2], rgb[:, :, 0])
    with pytest.raises(RecordingError, match="^unknown_encoding: .*yuv422"):
        colour_from_image("yuv422", 2, 3, 6, bytes(12))
    with pytest.raises(RecordingError, match="^truncated: "):
        colour_from_image("rgb8", 2, 3, 9, rgb.tobytes()[:10])


def test_depth_encodings_and_byte_order():
    mm = np.array([[0, 1000, 65535]], np.uint16)
    d, scale = depth_from_image("16UC1", 1, 3, 6, mm.astype(">u2").tobytes(), is_bigendian=True)
    assert scale == 1000.0 and d.dtype == np.uint16 and np.array_equal(d, mm)
    m = np.array([[np.nan, 1.25, -1.0]], np.float32)
    d, scale = depth_from_image("32FC1", 1, 3, 12, m.tobytes())
    assert scale is None and d.tolist() == [[0.0, 1.25, 0.0]]     # NaN and negative: no reading
    with pytest.raises(RecordingError, match="^unknown_encoding: .*8UC1"):
        depth_from_image("8UC1", 1, 3, 3, bytes(3))


def test_header_stamp_read_off_the_bytes():
    ros1 = struct.pack("<III", 7, 1700000000, 250_000_000) + b"rest"
    assert raw_stamp_s(ros1, is2=False) == pytest.approx(1700000000.25)
    cdr = bytes([0, 1, 0, 0]) + struct.pack("<iI", 12, 500_000_000)
    assert raw_stamp_s(cdr, is2=True) == pytest.approx(12.5)
    cdr_be = bytes([0, 0, 0, 0]) + struct.pack(">iI", 12, 500_000_000)
    assert raw_stamp_s(cdr_be, is2=True) == pytest.approx(12.5)


def test_px4_odometry_north_east_down_to_world():
    # 1 m north, 2 m east, 3 m up; nose east (yaw 90 deg): the body's x is world x (east)
    q = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    s = px4_odometry_sample(2_500_000, [1.0, 2.0, -3.0], q, 1)
    assert s.t_s == 2.5 and s.reset_counter == 1
    assert np.allclose(s.p_world, [2.0, 1.0, 3.0])
    assert np.allclose(quat_to_matrix(s.q_world_body), np.eye(3), atol=1e-12)


def test_matching_refuses_a_skew_over_the_bound():
    m = match_frame([10.0, 10.033, 10.066], [10.001, 10.040, 10.060], 0.07)
    assert m.colour_index == 2 and m.depth_index == 2 and m.skew_s == pytest.approx(-0.006)
    with pytest.raises(RecordingError, match="^skew: .*\\+30.0 ms"):
        match_frame([10.0], [10.03], 0.0, max_skew_s=0.02)


def test_registration_identity_and_a_shift():
    K = CameraIntrinsics(100.0, 100.0, 32.0, 24.0, 64, 48)
    d = np.full((48, 64), 2.0, np.float32)
    assert np.array_equal(register_depth(d, K, K, np.eye(4)), d)
    T = np.eye(4)
    T[0, 3] = 0.1                       # the depth camera 10 cm to the colour camera's right
    r = register_depth(d, K, K, T)      # a plane 2 m away: 100 * 0.1 / 2 = 5 px to the right
    assert np.all(r[:, :5] == 0) and np.all(r[:, 5:] == 2.0)
