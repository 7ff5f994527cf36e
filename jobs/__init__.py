"""The job database, the batch queue and the fabrication step machine.

Modules (see docs/jobs.md):

- ``db``: :class:`~jobs.db.JobDB`, one connection (SQLite in the data folder or PostgreSQL), audit events;
- ``backend``: what differs between SQLite and PostgreSQL (placeholders, write locks, errors);
- ``schema``: the tables as numbered migrations, for both backends;
- ``engine``: procrastinate as the task engine on PostgreSQL (compute queue, station queues, reaper);
- ``blobs``: job files by hash in a shared database, checked before a machine gets them;
- ``states``: job and step states and the transition rules;
- ``queue``: submit (all or nothing), claim with lease and fencing token, results, cancel, requeue;
- ``worker``: worker loops and processes (``embroform worker -j N``);
- ``steps``: the physical step machine (start, finish, confirm, redo, note, crash recovery);
- ``machine``: running one machine step at most once through a device adapter;
- ``devices``: adapters over ``controller/`` and the simulator's placeholder files;
- ``simulate``: one job from submission to done on mock machines;
- ``instructions``, ``materials``, ``files``, ``report``: operator texts, material edits, job folders, views.

Imports nothing of ``tui`` and never imports ``textual``.
"""
