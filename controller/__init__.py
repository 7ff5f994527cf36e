"""Devices: transports, GRBL laser and embroidery-machine drivers, and their mocks.

Imports nothing of ``jobs`` or ``tui``. The public API is small:

* :class:`controller.laser.LaserService` - one GRBL laser, jobs in a background thread;
* :class:`controller.embroidery.EmbroideryService` - one embroidery machine's volume and session;
* :mod:`controller.status` - the immutable status values they publish;
* :mod:`controller.errors` - ``DeviceError`` and its subclasses;
* :func:`controller.discovery.discover` - candidate machines and volumes;
* :mod:`controller.mock` - the GRBL simulator, the mock embroidery machine, fault injection.

See ``docs/controller.md``.
"""
