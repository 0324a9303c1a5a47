"""The stdout lines with which helper processes tell their launcher they are ready.

A process prints its line once it can do its job (the recorder: subscribed and its
own probe seen on the bus), so the launcher can start the rest of the graph. Kept
apart from the processes so that reading them costs the launcher no imports.
"""

from __future__ import annotations

RECORDER_READY = "antfield-recorder ready"
RECORDER_FILE = "antfield-recorder file"
"""The recorder opened another file (a split): ``antfield-recorder file path=PATH``."""
FOXGLOVE_READY = "antfield-foxglove ready"
