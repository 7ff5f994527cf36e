"""User interfaces: the ``embroform`` command line (``tui.cli``) and the Textual
dashboard (``tui.app``). The top of the dependency graph: it may import every
other package. ``textual`` is imported only by the dashboard modules, lazily,
so the command line starts fast.
"""
