"""Recording a run to MCAP and reading it back.

* :class:`RunWriter` writes a run file: one CDR channel per wire topic (raw bytes,
  ``ros2msg`` schema, plottable in Foxglove), a JSON events channel, and metadata
  (config, package versions, host, start time, command line).
* :func:`read_run` reads it back into numpy arrays per topic and field.
"""

from rtdsst.recording.mcap_writer import RunWriter, resolve_compression
from rtdsst.recording.reader import Event, RecordedTopic, Recording, RecordingError, parse_ros2msg, read_run

__all__ = [
    "Event",
    "RecordedTopic",
    "Recording",
    "RecordingError",
    "RunWriter",
    "parse_ros2msg",
    "read_run",
    "resolve_compression",
]
