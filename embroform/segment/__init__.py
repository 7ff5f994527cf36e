"""Stage 2, the segmentation: a mesh cut into patches that each flatten within the error bound.

:mod:`.stage` is the stage (built-in segmentation or imported labels);
:mod:`.topology` the mesh's edge and boundary tables, :mod:`.grow` the chart
growing on the dual graph, :mod:`.charts` the segmenter's working state and
:mod:`.arap` the as-rigid-as-possible flattening that judges a chart, and
:mod:`.coarse` segmenting a large mesh on a simplified copy.
"""

from .stage import Segmentation, segment, segmentation_from_labels

__all__ = ["Segmentation", "segment", "segmentation_from_labels"]
