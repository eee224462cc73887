# SPDX-License-Identifier: Apache-2.0
"""OAK cameras (Luxonis depthai 3) feeding a push-source LiveTracker.

A headset built on an OAK (an OAK-FFC with three mono IR sensors, say) delivers each camera's frames on a
depthai output queue. `OakFeeder` reads those queues, one thread a camera, and pushes every frame into the
tracker with its capture time; `open_oak` builds the device's pipeline and returns the queues. The feeder
depends only on what the queues hand out — `dai.ImgFrame` messages and the queue's closing — so recorded or
host-made frames on host-made queues stand in for a device in the tests.

Time: `ImgFrame.getTimestamp()` is the capture time already converted by depthai to the host's steady clock
(`dai::Clock`, std::chrono::steady_clock: CLOCK_MONOTONIC on Linux), the clock the tracker and V4L2 use; it is
what the synchronizer matches. depthai hands it out as a `datetime.timedelta`, so to the microsecond.
"""

from __future__ import annotations

import contextlib
import datetime
import os
import sys
import threading
from collections.abc import Iterator, Mapping

import numpy as np

from ._core import Error, LiveTracker, Recorder


@contextlib.contextmanager
def _logs_to_stderr() -> Iterator[None]:
    """depthai's logger writes to stdout (file descriptor 1), where `--json` reports and z go: what it says
    while this runs goes to stderr instead, with the other logs."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


try:
    with _logs_to_stderr():  # its import warns where it finds no USB access
        import depthai as dai
except ImportError as e:  # an optional dependency: `pip install hmdtrack[oak]`
    raise ImportError("hmdtrack.oak needs depthai 3 (pip install 'hmdtrack[oak]' or depthai>=3)") from e

# The image types the feeder understands: 8-bit ones whose first plane is the gray image (the luma plane of the
# YUV ones), and RAW16 as 16-bit gray.
GRAY8_TYPES = ("GRAY8", "RAW8", "YUV400p", "YUV420p", "NV12", "NV21")
GRAY16_TYPES = ("RAW16",)


def nanoseconds(t: datetime.timedelta) -> int:
    """A depthai timestamp in integer nanoseconds, without a float's rounding."""
    return ((t.days * 86_400 + t.seconds) * 1_000_000 + t.microseconds) * 1_000


def gray_image(frame: dai.ImgFrame) -> np.ndarray:
    """The frame's gray image, a view of the message's own buffer (which it keeps alive): uint8 for the 8-bit
    types and the luma plane of YUV ones, uint16 for RAW16. Error for any other type or a buffer too short."""
    kind = frame.getType().name
    width, height, stride = frame.getWidth(), frame.getHeight(), frame.getStride()
    if kind in GRAY8_TYPES:
        dtype, row = np.uint8, width
    elif kind in GRAY16_TYPES:
        dtype, row = np.uint16, 2 * width
    else:
        raise Error(f"OAK frame {frame.getSequenceNum()} (instance {frame.getInstanceNum()}): image type {kind}, "
                    f"expected one of {', '.join(GRAY8_TYPES + GRAY16_TYPES)}")
    data = frame.getData()
    if width <= 0 or height <= 0 or stride < row or stride % np.dtype(dtype).itemsize:
        raise Error(f"OAK frame {frame.getSequenceNum()}: {width}x{height} {kind} with rows of {stride} bytes")
    needed = (height - 1) * stride + row
    if data.size < needed:
        raise Error(f"OAK frame {frame.getSequenceNum()}: {data.size} bytes, a {width}x{height} {kind} frame with "
                    f"rows of {stride} bytes needs {needed}")
    rows = np.lib.stride_tricks.as_strided(data, shape=(height, row), strides=(stride, 1), writeable=False)
    return rows.view(dtype)


class OakFeeder:
    """Pushes the frames of depthai output queues, one per headset camera role, into `tracker`: a tracker made
    by `LiveTracker.push_source`, or a `Recorder.push_source`, with those cameras' sizes (anything with `push`
    and `end_of_stream`). One thread a queue, zero-copy (the message's buffer
    stays alive until the pipeline lets go of it). When every queue has closed (the device went away or the
    pipeline stopped) the stream ends (`end_of_stream`). A frame the tracker refuses — not the declared size or
    type — stops the feeding and `join()` raises its error; frames not taken (a full queue in real time) are
    counted, as the tracker counts them."""

    def __init__(self, tracker: LiveTracker | Recorder, queues: Mapping[str, dai.MessageQueue], poll_s: float = 0.1):
        if not queues:
            raise Error("OakFeeder: no queues")
        self._tracker = tracker
        self._queues = dict(queues)
        self._poll = datetime.timedelta(seconds=poll_s)
        self._stopping = threading.Event()
        self._lock = threading.Lock()
        self._error: BaseException | None = None
        # Pushed and taken by the tracker's or recorder's source (a recorder that then loses one counts it in its
        # own stats, as a tracker's capture queue does).
        self.frames = {role: 0 for role in self._queues}
        self.refused = {role: 0 for role in self._queues}  # pushed, not taken (counted by the tracker too)
        self._threads = [threading.Thread(target=self._feed, args=(role, q), name=f"oak-{role}", daemon=True)
                         for role, q in self._queues.items()]
        self._open = len(self._threads)

    def start(self) -> OakFeeder:
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        """Stops reading (the queues stay open) and ends the tracker's stream."""
        self._stopping.set()
        for t in self._threads:
            if t.is_alive() and t is not threading.current_thread():
                t.join()

    @property
    def error(self) -> BaseException | None:
        """What stopped the feeding, if something did (join() raises it)."""
        return self._error

    def join(self, timeout: float | None = None) -> bool:
        """Waits until every queue has closed or the feeding stopped; True once all threads are done. Raises
        the error that stopped a thread, if one did."""
        for t in self._threads:
            t.join(timeout)
        if self._error is not None:
            raise self._error
        return not any(t.is_alive() for t in self._threads)

    def _feed(self, role: str, queue: dai.MessageQueue) -> None:
        try:
            while not self._stopping.is_set():
                try:
                    msg = queue.get(self._poll)
                except dai.MessageQueue.QueueException:  # closed: this camera is done
                    break
                if msg is None:
                    continue
                if not isinstance(msg, dai.ImgFrame):
                    raise Error(f"OAK queue '{role}': a {type(msg).__name__} message, expected ImgFrame")
                if self._tracker.push(role, gray_image(msg), nanoseconds(msg.getTimestamp())):
                    self.frames[role] += 1
                else:
                    self.refused[role] += 1
        except BaseException as e:  # handed to join()
            with self._lock:
                if self._error is None:
                    self._error = e
            self._stopping.set()
        finally:
            with self._lock:
                self._open -= 1
                last = self._open == 0
            if last:
                self._tracker.end_of_stream()


def devices() -> list[dict]:
    """The OAK devices depthai finds: id, name, platform, protocol and state of each."""
    with _logs_to_stderr():
        found = dai.Device.getAllAvailableDevices()
    return [{"id": d.getDeviceId(), "name": d.name, "platform": d.platform.name, "protocol": d.protocol.name,
             "state": d.state.name} for d in found]


def open_oak(sockets: Mapping[str, str], width: int, height: int, fps: float,
             device: dai.Device | None = None) -> tuple[dai.Pipeline, dict[str, dai.MessageQueue]]:
    """Starts a depthai pipeline giving each headset role's camera (a board socket's name: CAM_A, CAM_B, ...) as
    width × height GRAY8 frames at `fps`, and returns it with one non-blocking output queue a role. `device`: an
    open `dai.Device`; by default the first one found. Keep the pipeline while the queues are read; its `stop()`
    closes them."""
    for role, socket in sockets.items():
        if not socket.startswith("CAM_") or not hasattr(dai.CameraBoardSocket, socket):
            raise Error(f"OAK camera for {role}: board socket {socket!r}, expected CAM_A ... CAM_J")
    with _logs_to_stderr():
        if device is None:
            found = dai.Device.getAllAvailableDevices()
            if not found:
                raise Error("no OAK device found (depthai sees none: is it plugged in, and is its USB device "
                            "accessible to this user?)")
            device = dai.Device(found[0])
        pipeline = dai.Pipeline(device)
        queues = {}
        for role, socket in sockets.items():
            camera = pipeline.create(dai.node.Camera).build(getattr(dai.CameraBoardSocket, socket))
            output = camera.requestOutput((width, height), dai.ImgFrame.Type.GRAY8, fps=fps)
            # A few frames of slack; the tracker's capture queue is where frames wait (dropped and counted there).
            queues[role] = output.createOutputQueue(maxSize=4, blocking=False)
        pipeline.start()
    return pipeline, queues
