"""Widgets of the dashboard (Textual only here and in tui/screens)."""
