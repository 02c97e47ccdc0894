"""The single-process drivers' recording: a factory that the driver calls once its nodes exist.

``simulate --record`` (:mod:`..localization.driver`, :mod:`..mapping.driver`) checks everything that can
be checked before a run with :func:`recorder_factory_for` (path, namespace, libraries, schemas); the
driver then calls the :class:`RecorderFactory` with its context, scenario and the tap on its nodes'
publishers (:mod:`.tap`), and spins the :class:`~.recorder.RecorderNode` it returns with the others.
"""

from __future__ import annotations

import os
from typing import Any

import rclpy

from ...core.scenario import Scenario
from ..interfaces import topics
from . import schemas
from .mcap_file import RecordingError, check_compression
from .output import Output, RecorderError, resolve_output
from .recorder import RECORDER_PARAMETERS, RecorderNode, summary_line
from .tap import PublisherTap


class RecorderFactory:
    """``factory(context, scenario, tap)`` -> the recording node of a single-process run (simulate).

    ``use_tap`` (default): the driver wraps its nodes' publishers in a :class:`~.tap.PublisherTap`
    and passes it here; otherwise (``tap`` None) the recorder subscribes over DDS as the
    ``recorder`` executable does."""

    def __init__(self, output: Output, namespace: str, compression: str = "zstd", use_tap: bool = True,
                 kind: str = "", **parameters: Any) -> None:
        self.output = output
        self.kind = kind  # the run's kind in the metadata where no scenario tells it (RecorderNode)
        self.namespace = namespace
        self.use_tap = use_tap
        self.parameters = {"compression": compression, "output": str(output.mcap), **parameters}
        self.recorder: RecorderNode | None = None

    def __call__(self, context: rclpy.context.Context, scenario: Scenario,
                 tap: PublisherTap | None = None) -> RecorderNode:
        from rclpy.parameter import Parameter

        self.recorder = RecorderNode(
            scenario=scenario, output=self.output, source="simulate", context=context, lightweight=True,
            namespace=self.namespace, tap=tap, kind=self.kind,
            parameter_overrides=[Parameter(k, value=v) for k, v in self.parameters.items()],
        )
        # the driver creates the agents and the world first and spins only after this returns
        try:
            self.recorder.wait_until_matched()
        except BaseException:
            self.recorder.close()
            raise
        return self.recorder

    @property
    def error(self) -> str | None:
        if self.recorder is None:
            return None
        st = self.recorder.stats
        return st.error if st is not None else self.recorder.error

    def summary(self) -> str:
        """One line for the driver's output: where, how many messages, complete or not."""
        if self.recorder is None or self.recorder.stats is None:
            return f"{self.output} (nothing recorded)"
        return summary_line(self.output, self.recorder.stats)


def recorder_factory_for(path: str | os.PathLike[str], namespace: str = topics.DEFAULT_NAMESPACE,
                         compression: str = "zstd", use_tap: bool = True, kind: str = "",
                         **parameters: Any) -> RecorderFactory:
    """Check everything that can be checked before a run (path, namespace, libraries); raises
    :class:`RecorderError` with a clear message otherwise."""
    try:
        topics.check_namespace(namespace)
    except ValueError as exc:
        raise RecorderError(f"namespace: {exc}") from None
    try:
        check_compression(compression)
        from .mcap_file import _mcap

        _mcap()
    except RecordingError as exc:
        raise RecorderError(str(exc)) from None
    for t in schemas.RECORDED_TYPES:
        try:
            schemas.schema_text(t)
        except schemas.SchemaNotFoundError as exc:
            raise RecorderError(str(exc)) from None
    unknown = set(parameters) - set(RECORDER_PARAMETERS)
    if unknown:
        raise RecorderError(f"unknown recorder parameters {sorted(unknown)}")
    return RecorderFactory(resolve_output(path), namespace, compression, use_tap, kind, **parameters)


def recording_for(path: str | os.PathLike[str] | None, namespace: str = topics.DEFAULT_NAMESPACE,
                  **options: Any) -> tuple[RecorderFactory | None, str | None]:
    """A driver's ``--record PATH``: ``(factory, None)``, ``(None, None)`` without a path, or ``(None, why)``
    when :func:`recorder_factory_for` refuses it (the driver prints it and exits with code 2)."""
    if path is None:
        return None, None
    try:
        return recorder_factory_for(path, namespace, **options), None
    except RecorderError as exc:
        return None, str(exc)
