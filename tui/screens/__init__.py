"""Panes and modal screens of the dashboard."""
