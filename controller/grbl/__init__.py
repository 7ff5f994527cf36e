"""GRBL 1.1: message tables, reply parsing, job preparation, and the streaming driver."""
