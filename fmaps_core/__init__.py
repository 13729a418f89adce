"""fmaps_core: functional maps between triangle meshes (Ovsjanikov et al., SIGGRAPH 2012), no Blender needed."""

from ._version import __version__ as __version__
from .errors import BasisError, FmapsError, MapError, MeshError, OptionError
from .geometry.mesh import Mesh
from .maps.pointwise import fmap_from_pointwise, pointwise_from_fmap
from .maps.refine import icp, zoomout
from .maps.solve import solve_energy, solve_linear
from .matching.api import match
from .matching.bases import match_bases
from .matching.result import Match
from .spectral.basis import Basis, compute_basis
from .spectral.descriptors import hks, landmark_functions, region_functions, wks
from .spectral.laplacian import laplacian

__all__ = [
    "Basis", "BasisError", "FmapsError", "MapError", "Match", "Mesh", "MeshError", "OptionError",
    "compute_basis", "fmap_from_pointwise", "hks", "icp", "landmark_functions", "laplacian", "match", "match_bases",
    "pointwise_from_fmap", "region_functions", "solve_energy", "solve_linear", "wks", "zoomout",
]
from .maps.evaluate import HeatGeodesics, cumulative_curve, geodesic_errors  # noqa: E402

__all__ += ["HeatGeodesics", "cumulative_curve", "geodesic_errors"]
from .maps.fmap import FunctionalMap, interpolate  # noqa: E402
from .maps.improve import improve_point_map  # noqa: E402
from .maps.transfer import transfer_coordinates, transfer_function, transfer_segmentation  # noqa: E402
from .maps.weights import barycentric_points, limit_and_normalize, pull_back_barycentric  # noqa: E402

__all__ += ["FunctionalMap", "improve_point_map", "interpolate", "transfer_coordinates", "transfer_function",
            "transfer_segmentation", "barycentric_points", "limit_and_normalize", "pull_back_barycentric"]
from .collection.collection import CollectionResult, map_collection  # noqa: E402

__all__ += ["CollectionResult", "map_collection"]
from .spectral.segment import Segmentation, segment  # noqa: E402

__all__ += ["Segmentation", "segment"]
from .matching.options import (  # noqa: E402
    BasisOptions,
    CandidateOptions,
    DescriptorOptions,
    EnergyOptions,
    MatchOptions,
    ProxyOptions,
    RefineOptions,
    SelectionOptions,
    VerificationOptions,
)

__all__ += ["BasisOptions", "CandidateOptions", "DescriptorOptions", "EnergyOptions", "MatchOptions", "ProxyOptions",
            "RefineOptions", "SelectionOptions", "VerificationOptions"]
