"""Recorded runs as rosbag2 bags (metadata.yaml version 9 + MCAP storage, as ROS 2 Jazzy writes them).

- ``fc_impedance.bags.writer``: :class:`~fc_impedance.bags.writer.BagWriter`, a thin wrapper around rosbags' rosbag2
  writer that stores each topic's type, Jazzy-style message definition, type hash and offered QoS.
- ``fc_impedance.bags.reader``: reads a bag back with rosbags' reader (the independent code path) into per-topic
  arrays, and builds the :class:`~fc_impedance.core.timeseries.TimeSeries` of a run of the graph.
- ``fc_impedance.bags.recover``: ``python -m fc_impedance.bags.recover BAG_DIR`` rebuilds a complete bag from one
  whose recorder was killed (no MCAP summary, no metadata.yaml).

The recorder node (``fc_impedance.nodes.recorder_node``) writes bags through ``BagWriter``.
"""

from fc_impedance.core.errors import FcImpedanceError


class BagError(FcImpedanceError):
    """A bag is missing, malformed, truncated, lacks a topic or holds an unexpected type (one-line message)."""


class BagExistsError(BagError):
    """The output directory of a new bag exists already: bags are never overwritten."""


class BagWriteError(BagError):
    """Writing a bag failed mid-recording (disk full, file too large, I/O error): the recording stops; what is on disk
    is sealed into a bag that readers open (``BagWriter.seal_after_write_error``)."""
