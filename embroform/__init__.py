"""EmbroForm pipeline: pure geometry and file writers.

Stages (paper section in brackets): mesh intake, developable segmentation and
flattening (4.1), patch graph, layout (4.1), merge points (4.2), lacing areas and
route (4.3, 3.3), stitch plan (3.1-3.3) and machine files (4.4, 5.2).

This package imports nothing of ``controller``, ``jobs`` or ``tui`` and never
touches a device, a database or a UI toolkit.
"""

__version__ = "0.1.0"
