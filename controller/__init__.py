"""Devices: transports, GRBL laser and embroidery-machine drivers, and their mocks.

Imports nothing of ``jobs`` or ``tui``.
"""
