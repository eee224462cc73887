# SPDX-License-Identifier: Apache-2.0
"""OAK capture (hmdtrack.oak) at its narrowest boundary: depthai's own host-side queues and ImgFrame messages,
made from the bundled recording, stand in for the device's output queues; z against the replay Tracker. The
pipeline on a device (`open_oak` past its checks) needs an OAK and is not run here."""

from __future__ import annotations

import datetime
import threading

import hmdtrack
import numpy as np
import pytest
from hmdtrack import oak  # depthai: requirements/dev.txt installs it (pip install "hmdtrack[oak]")
from hmdtrack.oak import dai


def _frame(image: np.ndarray, t_ns: int, kind=None, sequence=0) -> dai.ImgFrame:
    f = dai.ImgFrame()
    f.setFrame(np.ascontiguousarray(image))
    f.setWidth(image.shape[1])
    f.setHeight(image.shape[0])
    f.setType(kind or dai.ImgFrame.Type.GRAY8)
    f.setTimestamp(datetime.timedelta(microseconds=t_ns // 1000))
    f.setSequenceNum(sequence)
    return f


def test_timestamps_convert_to_integer_nanoseconds():
    assert oak.nanoseconds(datetime.timedelta(days=2, seconds=3, microseconds=456_789)) == \
        (2 * 86_400 + 3) * 10**9 + 456_789_000
    big = datetime.timedelta(microseconds=10**15 + 1)  # 31 years: beyond a double's microseconds
    assert oak.nanoseconds(big) == (10**15 + 1) * 1000


def test_gray_images_are_views_of_the_message_with_its_row_stride():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (6, 10), dtype=np.uint8)
    got = oak.gray_image(_frame(image, 0))
    np.testing.assert_array_equal(got, image)
    assert got.dtype == np.uint8 and not got.flags.writeable
    # Rows padded to 16 bytes, as the device's ISP aligns them: the padding is skipped.
    padded = np.zeros((6, 16), np.uint8)
    padded[:, :10] = image
    f = dai.ImgFrame()
    f.setData(padded.ravel())
    f.setWidth(10)
    f.setHeight(6)
    f.setStride(16)
    f.setType(dai.ImgFrame.Type.RAW8)
    np.testing.assert_array_equal(oak.gray_image(f), image)
    # NV12: the luma plane is the gray image; the chroma after it is left alone.
    nv12 = np.concatenate([image.ravel(), np.full(30, 128, np.uint8)])
    f = dai.ImgFrame()
    f.setData(nv12)
    f.setWidth(10)
    f.setHeight(6)
    f.setStride(10)
    f.setType(dai.ImgFrame.Type.NV12)
    np.testing.assert_array_equal(oak.gray_image(f), image)
    # RAW16: 16-bit gray, little-endian as the device writes it.
    deep = rng.integers(0, 1024, (6, 10), dtype=np.uint16)
    f = dai.ImgFrame()
    f.setData(deep.astype("<u2").view(np.uint8).ravel())
    f.setWidth(10)
    f.setHeight(6)
    f.setStride(20)
    f.setType(dai.ImgFrame.Type.RAW16)
    got = oak.gray_image(f)
    assert got.dtype == np.uint16
    np.testing.assert_array_equal(got, deep)


def test_frames_the_feeder_cannot_read_are_refused_by_name():
    colour = _frame(np.zeros((4, 12), np.uint8), 0, dai.ImgFrame.Type.BGR888i, sequence=7)
    colour.setWidth(4)
    with pytest.raises(hmdtrack.Error, match="frame 7 .*image type BGR888i, expected one of GRAY8"):
        oak.gray_image(colour)
    short = dai.ImgFrame()
    short.setData(np.zeros(50, np.uint8))  # a 10 x 6 image needs 60 bytes
    short.setWidth(10)
    short.setHeight(6)
    short.setStride(10)
    short.setType(dai.ImgFrame.Type.GRAY8)
    with pytest.raises(hmdtrack.Error, match="50 bytes, a 10x6 GRAY8 frame with rows of 10 bytes needs 60"):
        oak.gray_image(short)
    narrow = _frame(np.zeros((6, 10), np.uint8), 0)
    narrow.setStride(8)
    with pytest.raises(hmdtrack.Error, match="10x6 GRAY8 with rows of 8 bytes"):
        oak.gray_image(narrow)
    empty = dai.ImgFrame()
    empty.setType(dai.ImgFrame.Type.GRAY8)
    with pytest.raises(hmdtrack.Error, match="0x0 GRAY8"):
        oak.gray_image(empty)


def _tracker_and_queues(reader, model):
    cams = [{"role": c.role, "width": str(c.width), "height": str(c.height), "rate_hz": str(c.rate_hz)}
            for c in reader.cameras if c.role in hmdtrack.ROLES]
    live = hmdtrack.LiveTracker.push_source(cams, str(model), realtime=False)
    queues = {role: dai.MessageQueue(role, 8, True) for role in hmdtrack.ROLES}
    return live, queues


def test_frames_from_depthai_queues_track_as_the_replay_tracker(real_recording, default_model):
    reader = hmdtrack.RecordingReader(str(real_recording))
    expected = list(hmdtrack.Tracker(str(real_recording), str(default_model)))
    live, queues = _tracker_and_queues(reader, default_model)
    # depthai's timestamps are microseconds: the recording's hold, from the first headset frame, in them.
    first_us = expected[0].timestamp // 1000 * 1000
    live.hold_neutral_for((reader.neutral_hold_end - first_us) / 1e9)
    live.start()
    feeder = oak.OakFeeder(live, queues).start()
    got = []
    for r in expected:  # one headset frame at a time, as cameras at their rate would deliver them
        for k, role in enumerate(hmdtrack.ROLES):
            image = reader.read_image(reader.camera_for_role(role), int(r.frame_index[k]))
            queues[role].send(_frame(image, int(r.frame_timestamps[k]), sequence=int(r.frame_index[k])))
        got.append(live.next(5.0))
    assert not live.finished
    for q in queues.values():  # the device goes away: every queue closes
        q.close()
    assert feeder.join(10.0)
    assert live.next(5.0) is None and live.finished  # the stream ended with the queues
    live.stop()
    assert None not in got
    assert [g.timestamp for g in got] == [r.timestamp // 1000 * 1000 for r in expected]
    assert [g.neutral_hold for g in got] == [r.neutral_hold for r in expected]
    np.testing.assert_allclose(np.stack([g.z for g in got]), np.stack([r.z for r in expected]), atol=1e-6)
    assert feeder.frames == {role: len(expected) for role in hmdtrack.ROLES}
    assert feeder.refused == {role: 0 for role in hmdtrack.ROLES}


def test_a_frame_of_the_wrong_size_stops_the_feeding_and_reaches_join(real_recording, default_model):
    reader = hmdtrack.RecordingReader(str(real_recording))
    live, queues = _tracker_and_queues(reader, default_model)
    live.start()
    feeder = oak.OakFeeder(live, queues).start()
    queues["eye_left"].send(_frame(np.zeros((10, 10), np.uint8), 1_000_000))
    for t in feeder._threads:  # the one that failed ends the others' reading too
        t.join(10.0)
    with pytest.raises(hmdtrack.Error, match="eye_left: frame is 10x10 gray8, declared"):
        feeder.join(1.0)
    assert live.next(5.0) is None and live.finished  # the stream ended: nothing more will come
    live.stop()


def test_a_message_that_is_not_an_image_is_refused(real_recording, default_model):
    reader = hmdtrack.RecordingReader(str(real_recording))
    live, queues = _tracker_and_queues(reader, default_model)
    live.start()
    feeder = oak.OakFeeder(live, queues).start()
    queues["mouth"].send(dai.Buffer())
    with pytest.raises(hmdtrack.Error, match="OAK queue 'mouth': a Buffer message, expected ImgFrame"):
        while not feeder.join(0.1):
            pass
    live.stop()


def test_stop_ends_the_stream_with_the_queues_still_open(real_recording, default_model):
    reader = hmdtrack.RecordingReader(str(real_recording))
    live, queues = _tracker_and_queues(reader, default_model)
    live.start()
    feeder = oak.OakFeeder(live, queues, poll_s=0.01).start()
    stopper = threading.Thread(target=feeder.stop)
    stopper.start()
    stopper.join(10.0)
    assert not stopper.is_alive() and feeder.join(0.0)
    assert live.next(5.0) is None and live.finished
    assert not any(q.isClosed() for q in queues.values())
    live.stop()
    with pytest.raises(hmdtrack.Error, match="no queues"):
        oak.OakFeeder(live, {})


def test_open_oak_names_a_bad_socket_and_a_missing_device():
    with pytest.raises(hmdtrack.Error, match="OAK camera for mouth: board socket 'LEFTISH'"):
        oak.open_oak({"mouth": "LEFTISH"}, 400, 400, 90.0)
    with pytest.raises(hmdtrack.Error, match="board socket 'RGB'"):  # a depthai name, but not a board socket's
        oak.open_oak({"mouth": "RGB"}, 400, 400, 90.0)
    if dai.Device.getAllAvailableDevices():
        pytest.skip("an OAK is attached: the missing device's message cannot be seen")
    with pytest.raises(hmdtrack.Error, match="no OAK device found"):
        oak.open_oak({"mouth": "CAM_A", "eye_left": "CAM_B", "eye_right": "CAM_C"}, 400, 400, 90.0)
