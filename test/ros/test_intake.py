"""The node's input queue: when processing falls behind, the oldest frame goes, and is counted."""

import threading

from stabilizer_ros.ros.intake import Intake


def test_a_full_queue_drops_its_oldest_frame_and_counts_it():
    """Five frames into a queue of three: the first two go, the last three are taken in order."""
    intake = Intake(3)
    dropped = [intake.put(frame) for frame in range(5)]
    assert dropped == [False, False, False, True, True]
    assert [intake.take(0.0)[0] for _ in range(4)] == [2, 3, 4, None]
    values, problems = intake.report()
    assert (values['frames_in'], values['frames_dropped'], problems) == ('3', '2', 2)


def test_stop_lets_the_worker_take_what_is_queued_first():
    """After stop(), every queued frame is still taken, then take() says stopping."""
    intake = Intake(10)
    for frame in range(3):
        intake.put(frame)
    intake.stop()
    expected = [(0, False), (1, False), (2, False), (None, True)]
    assert [intake.take(1.0) for _ in range(4)] == expected


def test_a_waiting_worker_wakes_for_a_frame():
    """take() waiting with a long timeout returns as soon as another thread puts a frame."""
    intake = Intake(10)
    taken = []
    worker = threading.Thread(target=lambda: taken.append(intake.take(30.0)))
    worker.start()
    intake.put('frame')
    worker.join(5.0)
    assert taken == [('frame', False)]
