"""The weight maths now lives in fmaps_core.maps.weights; the add-on's names for it until api.py calls it there."""

from ._core import fc

TRANSFER_METHODS = fc.maps.weights.TRANSFER_METHODS
BLEND_MODES = fc.maps.weights.BLEND_MODES
barycentric_points = fc.maps.weights.barycentric_points
pull_back_barycentric = fc.maps.weights.pull_back_barycentric
clip_unit = fc.maps.weights.clip_unit
limit_and_normalize = fc.maps.weights.limit_and_normalize
blend = fc.maps.weights.blend
