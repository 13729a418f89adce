"""The options of :func:`fmaps_core.match`, in groups, each declared once: type, allowed values, default, doc.

Every option is a field of a frozen dataclass declared with :func:`option`; the dataclass checks its
fields when it is made (:func:`check`), so a bad value fails at once with one line naming the option,
the value and what is allowed (:class:`fmaps_core.OptionError`). The command line and the Blender add-on
read their defaults and allowed values from here (:func:`declared`).
"""

from __future__ import annotations

import numbers
import os
from dataclasses import MISSING, dataclass, field, fields, replace

from ..errors import OptionError

__all__ = ["BasisOptions", "CandidateOptions", "DescriptorOptions", "EnergyOptions", "MatchOptions", "Option", "ProxyOptions",
           "RefineOptions", "SelectionOptions", "VerificationOptions", "check", "declared"]


@dataclass(frozen=True)
class Option:
    """How one option is declared.

    Its kind ("int", "real", "bool", "choice", "path" or "ints": a whole
    number or a list of them), its default, a one-line doc, an inclusive lower bound ``low`` (or an
    exclusive one, ``above``), the allowed ``choices`` (value -> one-line doc), whether None is allowed
    (``none``: what None means), and the range interfaces offer (``ui``, within the allowed one).
    """

    kind: str
    default: object
    doc: str
    low: float | None = None
    above: float | None = None
    choices: dict | None = None
    none: str | None = None
    ui: tuple | None = None

    def allowed(self) -> str:
        """What is allowed, in words (the end of an :class:`OptionError`'s message)."""
        if self.kind == "choice":
            text = "one of " + ", ".join(repr(c) for c in self.choices)
        elif self.kind == "bool":
            text = "True or False"
        elif self.kind == "path":
            text = "a folder path"
        else:
            what = "a number" if self.kind == "real" else "a whole number"
            bound = (f" of at least {self.low:g}" if self.low is not None
                     else f" above {self.above:g}" if self.above is not None else "")
            text = what + bound + (" or a non-empty list of them" if self.kind == "ints" else "")
        return text + (f" (or None: {self.none})" if self.none else "")


def _whole(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _listed(value) -> list | None:
    """A whole number or a list, tuple or 1-d array of values as a list (None for anything else)."""
    if _whole(value):
        return [value]
    if isinstance(value, (list, tuple)):
        return list(value)
    if getattr(value, "ndim", None) == 1:
        return value.tolist()
    return None


def _fits(spec: Option, value) -> bool:
    if value is None:
        return spec.none is not None
    if spec.kind == "choice":
        return isinstance(value, str) and value in spec.choices
    if spec.kind == "bool":
        return isinstance(value, bool) or (type(value).__module__ == "numpy" and type(value).__name__ in ("bool", "bool_"))
    if spec.kind == "path":
        return isinstance(value, (str, os.PathLike))
    if spec.kind == "ints":
        values = _listed(value)
        return bool(values) and all(_fits(replace(spec, kind="int"), v) for v in values)
    number = _whole(value) or (spec.kind == "real" and isinstance(value, numbers.Real) and not isinstance(value, bool)
                               and value == value)  # not NaN
    return number and (spec.low is None or value >= spec.low) and (spec.above is None or value > spec.above)


def check(name: str, value, spec: Option) -> None:
    """Raise :class:`OptionError` unless ``value`` is allowed for the option ``name``."""
    if not _fits(spec, value):
        raise OptionError(f"{name}={value!r} is not allowed: {name} must be {spec.allowed()}.")


def option(kind: str, default, doc: str, **spec):
    """A dataclass field declared as an option (see :class:`Option`)."""
    return field(default=default, metadata={"option": Option(kind, default, doc, **spec)})


_KIND = {"int": "int", "real": "float", "bool": "bool", "choice": "str", "path": "str", "ints": "int or list of int"}


def _documented(cls):
    """Append a numpydoc Parameters section, written from the declarations, to the class's docstring."""
    lines = ["", "Parameters", "----------"]
    for f in fields(cls):
        o = f.metadata.get("option")
        if o is None:
            lines += [f"{f.name} : {f.type}", f"    The {f.name} options."]
            continue
        kind = "{" + ", ".join(repr(c) for c in o.choices) + "}" if o.choices else _KIND[o.kind]
        doc = o.doc[:1].upper() + o.doc[1:]
        lines += [f"{f.name} : {kind}{' or None' if o.none else ''}, default {o.default!r}",
                  f"    {doc}." if o.choices else f"    {doc}; {o.allowed()}."]
        lines += [f"    ``{c!r}``: {text}." for c, text in (o.choices or {}).items()]
    cls.__doc__ = cls.__doc__.rstrip() + "\n" + "\n".join("    " + ln if ln else "" for ln in lines) + "\n"
    return cls


class _Checked:
    """Checks every declared option of the dataclass when it is made."""

    def __post_init__(self):
        for f in fields(self):
            if "option" in f.metadata:
                check(f.name, getattr(self, f.name), f.metadata["option"])


@_documented
@dataclass(frozen=True)
class BasisOptions(_Checked):
    """The Laplace-Beltrami bases (§5.1): how many eigenfunctions, which Laplacian, where to cache them."""

    k: int = option("int", 100, "eigenfunctions per shape (the size of C)", low=2, ui=(20, 300))
    laplacian_weights: str = option("choice", "auto", "the Laplacian's edge weights", choices={
        "auto": "robust on non-manifold or zero-area faces, else cotangent",
        "cotangent": "the standard finite-element weights",
        "uniform": "the paper's unweighted graph Laplacian (§5.1)",
        "robust": "the intrinsic Delaunay Laplacian of the tufted cover (Sharp & Crane 2020)"})
    denoise: int | None = option("int", None, "smoothing steps on a copy of each mesh before its Laplacian and "
                                 "descriptors (0: the meshes as given)", low=0,
                                 none="10 on both meshes when either is noisy, else none")
    cache_dir: str | None = option("path", None, "folder to keep bases in", none="no cache")


@_documented
@dataclass(frozen=True)
class DescriptorOptions(_Checked):
    """The corresponding functions the energy preserves (§5.1, §5.3)."""

    descriptors: str = option("choice", "wks", "spectral descriptors", choices={
        "wks": "wave kernel signature (Aubry et al. 2011)", "hks": "heat kernel signature (Sun et al. 2009)",
        "both": "both side by side"})
    n_descriptors: int = option("int", 100, "energies or times of the descriptors", low=1)
    descriptor_step: int = option("int", 5, "every this many-th descriptor is used", low=1)
    extrinsic: bool = option("bool", True, "add local surface heights (tell a body's front from its back)")
    landmark_radius: float = option("real", 0.05, "landmark functions' radius, fraction of sqrt(area)", above=0)


@_documented
@dataclass(frozen=True)
class EnergyOptions(_Checked):
    """The weights of the energy's terms (§5.2-5.3; orientation: Ren et al. 2018)."""

    w_descr: float = option("real", 1.0, "descriptor preservation", low=0)
    w_lap: float = option("real", 1e-2, "commutativity with the Laplacians", low=0)
    w_dcomm: float = option("real", 1e-1, "commutativity with the descriptors' multiplication operators", low=0)
    w_orient: float = option("real", 1.0, "commutativity with the orientation operators", low=0)


@_documented
@dataclass(frozen=True)
class CandidateOptions(_Checked):
    """The starts the energy is solved from: sizes, sign-flip starts, rigid-alignment starts."""

    k_init: int | tuple = option("ints", 20, "size(s) of the maps solved before refinement (at most k)", low=2)
    sign_modes: int = option("int", 6, "eigenfunctions whose signs the sign-flip starts flip (0: none)", low=0)
    sign_candidates: int = option("int", 8, "sign-flip starts kept (0: none)", low=0)
    w_pin: float = option("real", 3.0, "weight pinning a sign-flip start's eigenfunctions (0: the bare diagonal)", low=0)
    rigid_starts: int = option("int", 2, "starts from the best rigid alignments (0: none)", low=0)
    w_coords: float = option("real", 3.0, "weight of the aligned coordinates in a rigid start", low=0)

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "k_init", tuple(sorted({int(x) for x in _listed(self.k_init)})))


@_documented
@dataclass(frozen=True)
class SelectionOptions(_Checked):
    """How the cheaply refined candidates are scored and one is chosen."""

    k_select: int = option("int", 50, "size at which the candidates are compared", low=2)
    w_orient_select: float = option("real", 0.5, "weight of the orientation residual in the score", low=0)
    w_rigid: float = option("real", 5.0, "weight of patch rigidity in the score (0: skip)", low=0)
    rigid_radius: float = option("real", 0.2, "patch radius for rigidity, fraction of sqrt(area)", above=0)


@_documented
@dataclass(frozen=True)
class VerificationOptions(_Checked):
    """How many distinct maps are refined and judged by fine heights and seams (zoomout only)."""

    n_verify: int = option("int", 4, "maps refined and compared (1: the chosen one only)", low=1)
    apart_radius: float = option("real", 0.03, "distance beyond which two maps send a point apart (a mean below it: "
                                 "one map), fraction of sqrt(area)", low=0)


@_documented
@dataclass(frozen=True)
class RefineOptions(_Checked):
    """The refinement of the chosen map to size k and its point map (§6)."""

    refine: str = option("choice", "zoomout", "refinement", choices={
        "zoomout": "ZoomOut (Melzi et al. 2019)", "icp": "spectral ICP (§6.2) at size k",
        "none": "the chosen candidate as it is (zeros beyond its size)"})
    zoomout_step: int = option("int", 4, "eigenfunctions added per ZoomOut step", low=1)
    icp_iterations: int = option("int", 20, "ICP iterations", low=1)
    n_samples: int | None = option("int", 2000, "vertices per shape in ZoomOut's inner loop", low=1, none="all")
    k_precise: int | None = option(
        "int", None, "size of a final ZoomOut on every vertex in larger bases, above k, followed by a "
        "deformation of the source onto the target and matching in 3-D (finer maps between bodies of one kind; "
        "costs one more basis per mesh; 150: about 2.3-3x the match time)", low=3,
        none="no precision stage")


@_documented
@dataclass(frozen=True)
class ProxyOptions(_Checked):
    """Large meshes are matched on geodesic-Voronoi proxies and the map lifted to every vertex (proxy.py)."""

    proxy_vertices: int = option("int", 24000, "proxy size in vertices: fewer is faster, more is finer", low=100,
                                 ui=(2000, 200000))
    proxy_above: int | None = option("int", 50000, "meshes above this many vertices go through a proxy", low=0,
                                     none="never")
    proxy_shared: bool = option("bool", True, "one proxy for two meshes of the same connectivity")


_GROUPS = {"basis": BasisOptions, "descriptors": DescriptorOptions, "energy": EnergyOptions,
           "candidates": CandidateOptions, "selection": SelectionOptions, "verification": VerificationOptions,
           "refine": RefineOptions, "proxy": ProxyOptions}


@_documented
@dataclass(frozen=True)
class MatchOptions(_Checked):
    """Every option of :func:`fmaps_core.match`: the groups and three options of the whole match.

    ``MatchOptions.from_keywords(k=60, refine="icp")`` takes match()'s keyword names;
    :meth:`keywords` gives them back.
    """

    basis: BasisOptions = field(default_factory=BasisOptions)
    descriptors: DescriptorOptions = field(default_factory=DescriptorOptions)
    energy: EnergyOptions = field(default_factory=EnergyOptions)
    candidates: CandidateOptions = field(default_factory=CandidateOptions)
    selection: SelectionOptions = field(default_factory=SelectionOptions)
    verification: VerificationOptions = field(default_factory=VerificationOptions)
    refine: RefineOptions = field(default_factory=RefineOptions)
    proxy: ProxyOptions = field(default_factory=ProxyOptions)
    orientation: str = option("choice", "preserving", "the map's orientation", choices={
        "preserving": "orientation-preserving map: keeps left and right (characters)",
        "reversing": "orientation-reversing map: the mirror image", "any": "no orientation criterion"})
    n_jobs: int = option("int", 1, "processes for the bases, descriptors and scoring (forked, Linux; 1 in Blender)", low=1)
    method: str = option("choice", "default", "the pipeline", choices={
        "default": "the pipeline of fmaps_core.match", "paper2012": "the paper's segment-based pipeline (§7.1)"})

    def __post_init__(self):
        super().__post_init__()
        for name, cls in _GROUPS.items():
            if not isinstance(getattr(self, name), cls):
                raise OptionError(f"{name}={getattr(self, name)!r} is not allowed: {name} must be a {cls.__name__}.")
        k, k_init = self.basis.k, self.candidates.k_init
        if self.method == "default" and k < k_init[-1]:  # the paper's pipeline has no k_init
            raise OptionError(f"k_init={list(k_init)} is not allowed with k={k}: need 2 <= k_init <= k.")
        k_precise = self.refine.k_precise
        if self.method == "default" and k_precise is not None and k_precise <= k:
            raise OptionError(f"k_precise={k_precise} is not allowed with k={k}: k_precise must be above k "
                              "(or None: no precision stage).")

    @classmethod
    def from_keywords(cls, **keywords) -> MatchOptions:
        """The options from :func:`fmaps_core.match`'s keyword names (unnamed ones at their defaults)."""
        unknown = set(keywords) - set(_owner())
        if unknown:
            raise OptionError(f"unknown option {sorted(unknown)[0]!r}; the options are {', '.join(sorted(_owner()))}.")
        groups = {name: group(**{f.name: keywords[f.name] for f in fields(group) if f.name in keywords})
                  for name, group in _GROUPS.items()}
        top = {f.name: keywords[f.name] for f in fields(cls) if "option" in f.metadata and f.name in keywords}
        return cls(**groups, **top)

    def keywords(self) -> dict:
        """The options under :func:`fmaps_core.match`'s keyword names."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if "option" in f.metadata}
        for name in _GROUPS:
            group = getattr(self, name)
            out.update({f.name: getattr(group, f.name) for f in fields(group)})
        return out

    def with_keywords(self, **keywords) -> MatchOptions:
        """These options with some changed, by keyword name."""
        return MatchOptions.from_keywords(**{**self.keywords(), **keywords})


def _owner() -> dict:
    """Keyword name -> the dataclass declaring it."""
    out = {f.name: MatchOptions for f in fields(MatchOptions) if "option" in f.metadata}
    for group in _GROUPS.values():
        out.update({f.name: group for f in fields(group)})
    return out


def declared(name: str) -> Option:
    """How the option ``name`` (a keyword of :func:`fmaps_core.match`) is declared: default, doc, allowed values."""
    cls = _owner().get(name)
    if cls is None:
        raise OptionError(f"unknown option {name!r}.")
    f = next(f for f in fields(cls) if f.name == name)
    assert f.default is not MISSING
    return f.metadata["option"]
