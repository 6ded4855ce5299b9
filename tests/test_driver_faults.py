"""An output that raises on a frame costs that output its frame, never the show: the other outputs and the
recording get every frame, and the failures are counted where the outputs' losses are."""

from __future__ import annotations

import numpy as np

from offline import Take, learn
from stream.driver import Driver, sink_label
from stream.outputs import describe_sink_errors, outputs_health, sink_errors
from stream.report import Recorder


class Flaky:
    """A sink that raises on every third frame, as a bug in an output would."""

    label = "osc"
    address = ("127.0.0.1", 9)

    def __init__(self) -> None:
        self.sent = 0
        self.errors = 0

    def send(self, frame) -> None:
        if frame.index % 3 == 0:
            raise OverflowError("float too large to pack with f format")
        self.sent += 1

    def stats(self, received, emitted, dropped) -> None:
        pass

    def close(self) -> None:
        pass


def test_an_output_that_raises_loses_its_frames_and_the_show_goes_on(caplog) -> None:
    rng = np.random.default_rng(3)
    take = Take(rng.normal(size=(90, 6, 3)).cumsum(axis=0) * 0.1, 60.0)
    model = learn(take)
    flaky, recorder = Flaky(), Recorder()
    driver = Driver(model, 6, [flaky, recorder], keep_plans=False)
    for k, x in enumerate(take.positions):
        driver.push(k, k / take.fps, x)
    driver.close()
    assert driver.emitted == 90 and recorder.index == list(range(90))  # the recording has every frame
    failed = len(range(0, 90, 3))
    assert flaky.failed == failed and flaky.sent == 90 - failed
    assert sink_errors([flaky, recorder]) == {"osc 127.0.0.1:9": {"failed": failed}}
    assert f"osc 127.0.0.1:9 failed {failed}" in outputs_health([flaky])
    assert describe_sink_errors([flaky]) == f"; outputs lost or changed: osc 127.0.0.1:9 failed {failed}"
    errors = [r for r in caplog.records if r.levelname == "ERROR"]
    assert len(errors) == 1 and "OverflowError" in errors[0].getMessage()  # logged once, then counted


def test_outputs_are_named_as_the_summary_names_them() -> None:
    assert sink_label(Flaky()) == "osc 127.0.0.1:9"
    assert sink_label(Recorder()) == "recorder"
