"""The project's one exception hierarchy.

``EmbroFormError`` is the base of every error the software raises on purpose.
Every error carries a one-paragraph ``message`` saying what is wrong and a
``hint`` saying what the user can do; the command line prints both and exits
non-zero, without a traceback unless ``--debug`` is given.

::

    EmbroFormError
    ├── InputError            bad user input (paths, options, files)
    │   ├── MeshError         a mesh that cannot become a pull-up object
    │   └── LabelsError       a segmentation labels file that does not fit the mesh
    ├── ParamsError           parameters out of range or inconsistent
    ├── StageError            a pipeline stage could not produce a valid result
    │   ├── SegmentationError
    │   ├── FlattenError
    │   └── LayoutError
    ├── Cancelled             a cancel token was set
    └── (controller.errors.DeviceError and jobs.errors.JobError derive from it too)
"""

from __future__ import annotations


class EmbroFormError(Exception):
    """Base of all deliberate errors.

    Parameters
    ----------
    message : str
        What is wrong, in one paragraph, naming the defect and where.
    hint : str, optional
        What the user can do about it.
    """

    exit_code = 2

    def __init__(self, message: str, hint: str = "") -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        if self.hint:
            return f"{self.message} {self.hint}"
        return self.message


class InputError(EmbroFormError):
    """The user gave something that cannot be used (file, path, option)."""


class MeshError(InputError):
    """The mesh cannot become a pull-up object (open, several bodies, ...)."""


class LabelsError(InputError):
    """A face-labels file does not match the mesh or gives non-disk patches."""


class ParamsError(EmbroFormError):
    """A parameter is out of range or inconsistent with another."""


class StageError(EmbroFormError):
    """A pipeline stage could not produce a valid result."""

    stage = "pipeline"


class SegmentationError(StageError):
    stage = "segment"


class FlattenError(StageError):
    stage = "flatten"


class LayoutError(StageError):
    stage = "layout"


class Cancelled(EmbroFormError):
    """The operation was cancelled through its cancel token."""

    exit_code = 130

    def __init__(self, message: str = "Cancelled by request.", hint: str = "") -> None:
        super().__init__(message, hint)
