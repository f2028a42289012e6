"""A recorder started off the critical path: importing Rerun takes about 0.5 s, so
`hil` opens its link first and builds the recorder in a thread meanwhile.

Steps taken before the recorder is ready are kept (their counters copied, as they
change) and handed to it, in order, as soon as it is; nothing is lost. This module
does not import Rerun itself.
"""
from __future__ import annotations

import copy
import threading
from pathlib import Path


class BackgroundRecorder:
    """An observer with the Recorder's face (`step`, `series`, `close`, `path`, `spawned`)."""

    def __init__(self, make, path: Path, sess):
        self.path = Path(path)
        self._rec = None
        self._error: BaseException | None = None
        self._early: list = []
        self._early_series: list = []
        self._thread = threading.Thread(target=self._build, args=(make, path, sess),
                                        name="xquad-recorder-start", daemon=True)
        self._thread.start()

    def _build(self, make, path, sess) -> None:
        try:
            self._rec = make(path, sess)
        except BaseException as e:          # raised again in the loop's thread, at the next step
            self._error = e

    def _ready(self):
        if self._error is not None:
            e, self._error = self._error, None
            raise e
        rec = self._rec
        if rec is not None and (self._early or self._early_series):
            early, self._early = self._early, []
            for s in early:
                rec.step(s)
            series, self._early_series = self._early_series, []
            for row in series:
                rec.series(*row)
        return rec

    def step(self, sample) -> None:
        rec = self._ready()
        if rec is None:
            self._early.append(sample._replace(counters=copy.copy(sample.counters)))
        else:
            rec.step(sample)

    def series(self, entity: str, t_s: float, values) -> None:
        rec = self._ready()
        if rec is None:
            self._early_series.append((entity, t_s, values))
        else:
            rec.series(entity, t_s, values)

    @property
    def spawned(self) -> bool:
        return bool(getattr(self._rec, "spawned", False))

    def close(self) -> None:
        self._thread.join()
        rec = self._ready()
        if rec is not None:
            rec.close()


def background_factory(**kwargs):
    """Like recording.recorder_factory(**kwargs), but the recorder starts in a thread."""
    def make(path: Path, sess) -> BackgroundRecorder:
        def build(p, s):
            from .recording import recorder_factory
            return recorder_factory(**kwargs)(p, s)
        return BackgroundRecorder(build, path, sess)
    return make
