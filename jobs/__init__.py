"""The job database, the batch queue and the fabrication step machine.

Imports nothing of ``tui`` and never imports ``textual``.
"""
