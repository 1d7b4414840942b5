"""Recording a run to MCAP and reading it back.

* :class:`RunWriter` writes a run file: one channel per wire topic (the Zenoh key),
  an events channel and metadata records (config, package versions, host, start
  time, command line, wire layouts, and at a clean stop a summary).
* :func:`read_run` reads it back into numpy arrays per topic and field.

Design: each wire message is stored as its raw bytes behind a 4-byte CDR header
(message encoding ``cdr``, schema ``ros2msg``): the wire layouts are naturally
aligned, so they *are* XCDR1 structs. Recording is lossless (float64 bits as
sent) and cheap (no decoding: ~5 us per message with zstd, against ~14 us more to
decode to JSON), and Foxglove (or any ROS 2 .msg/CDR decoder, e.g. ``mcap_ros2``)
plots every field by name; MCAP topics are the Zenoh keys, unchanged. Events use
the ``foxglove.Log`` JSON schema (Foxglove's Log panel).

A recorder killed without closing leaves a file with no footer. The mcap
package's seeking reader (``mcap.reader.make_reader`` on a file) then fails
(it looks for the footer); its ``NonSeekingReader`` streams the messages up to
the cut and then raises ``EndOfFile``. :func:`read_run` reads every complete
chunk and sets ``truncated``. ``mcap recover`` (the Go CLI) rewrites such a file
with an index.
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
