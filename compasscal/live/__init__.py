"""``compasscal live``: a calibration that grows while the sensor turns, shown on a local web page.

``sources`` (serial, UDP, stdin, MAVLink, replay) feed ``session.LiveSession``, which keeps the consecutive stream
(``stream``) and refits it in the background (``refit``, in a worker process) with the same pipeline and thresholds
as ``calibrate`` (its verdict on the same samples), and a thinned, bounded buffer spread over the sphere
(``buffer``) for the picture; ``server`` serves the page (``static/``) and the JSON/websocket API.
"""

from .buffer import ThinnedBuffer
from .lines import LineParser, Samples
from .session import LiveOptions, LiveSession
from .sources import SOURCE_KINDS, SourceSpec, make_source, parse_source

__all__ = ["LineParser", "LiveOptions", "LiveSession", "SOURCE_KINDS", "Samples", "SourceSpec", "ThinnedBuffer",
           "make_source", "parse_source"]
