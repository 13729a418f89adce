"""The bases a match expresses C in: whole meshes, main parts or proxies, on every input vertex."""

from __future__ import annotations

from ..errors import OptionError
from ..geometry.components import several_parts
from ..geometry.mesh import as_mesh
from ..geometry.smooth import denoised, pair_steps
from ..spectral.basis import Basis, extend_basis, spread_to_loose, unit_bases
from ..spectral.layer import layer_bases, offset_copy, valid_layer
from .holes import closed_pair, cut_rows
from .loose import in_faces, on_surface, restricted_basis
from .options import BasisOptions, ProxyOptions
from .proxy import DEFAULT_ABOVE, DEFAULT_VERTICES, check_proxy, lift_basis, proxies

__all__ = ["match_bases"]


def match_bases(source, target, k: int = BasisOptions.k, *, laplacian_weights: str = BasisOptions.laplacian_weights,
                proxy_vertices: int = DEFAULT_VERTICES, proxy_above: int | None = DEFAULT_ABOVE,
                proxy_shared: bool = ProxyOptions.proxy_shared, denoise: int | None = BasisOptions.denoise,
                layer: dict | None | str = "auto", source_basis: Basis | None = None,
                target_basis: Basis | None = None, cache_dir=None, n_jobs: int = 1):
    """The two bases that :func:`match` with these options expresses C in, on every input vertex.

    Usually the unit-area bases of the meshes; for meshes in several parts those of the main parts
    (zero off them), for meshes above ``proxy_above`` vertices those of their proxies, interpolated to
    every vertex. Deterministic, so a loaded Match's C can be used again:
    ``fmaps_core.transfer_function(m.C, *match_bases(source, target, max(m.C.shape)), f)``, with the options
    the match had (:meth:`Match.rebuild_bases` uses ``m.basis_options()``).
    ``source_basis`` / ``target_basis``: precomputed bases of the meshes, used (as by match) only when
    neither the parts nor the proxy path applies. ``layer``: a match's ``info["layer"]`` (None: no layer), or
    "auto" to look for one as match does; a recorded layer's mesh gets its offset copy's basis, not a given one.
    """
    check_proxy(proxy_vertices, proxy_above, proxy_shared)
    if not (isinstance(layer, str) and layer == "auto" or valid_layer(layer)):
        raise OptionError(f"layer={layer!r} is not allowed: it is a match's info['layer'] ({{'mesh': 'source' or "
                          f"'target', 'thickness': nonzero, negative inward}}), None (no layer) or 'auto' (looked for as "
                          "match does).")

    src, tgt = as_mesh(source, "source"), as_mesh(target, "target")
    denoise = pair_steps(src, tgt, denoise, source_basis is not None or target_basis is not None)  # as match decides it
    used_s, used_t = in_faces(src), in_faces(tgt)
    if not (used_s.all() and used_t.all()):  # as match: without the vertices in no face, then on every vertex
        bs, bt = match_bases(on_surface(src, used_s), on_surface(tgt, used_t), k, laplacian_weights=laplacian_weights,
                             proxy_vertices=proxy_vertices, proxy_above=proxy_above, proxy_shared=proxy_shared,
                             denoise=denoise, layer=layer, source_basis=restricted_basis(source_basis, used_s, "source"),
                             target_basis=restricted_basis(target_basis, used_t, "target"), cache_dir=cache_dir,
                             n_jobs=n_jobs)
        return spread_to_loose(bs, src.vertices, used_s), spread_to_loose(bt, tgt.vertices, used_t)
    common = dict(laplacian_weights=laplacian_weights, proxy_vertices=proxy_vertices, proxy_shared=proxy_shared,
                  denoise=denoise, layer=layer, cache_dir=cache_dir, n_jobs=n_jobs)
    several = several_parts(src, tgt)
    if several is not None:  # as match_parts: the main parts' bases, zero elsewhere
        ms, mt = several[0][0], several[1][0]
        bs, bt = match_bases(ms.submesh(src, "part0"), mt.submesh(tgt, "part0"), k, proxy_above=proxy_above, **common)
        return extend_basis(bs, ms.vertices, src.n_vertices), extend_basis(bt, mt.vertices, tgt.n_vertices)
    cs, ct = closed_pair(src, tgt, source_basis is None, target_basis is None)
    if cs is not src or ct is not tgt:  # as match_single: holes one mesh has and the other has not closed
        bs, bt = match_bases(cs, ct, k, proxy_above=proxy_above, source_basis=source_basis, target_basis=target_basis,
                             **common)
        return cut_rows(bs, src.n_vertices), cut_rows(bt, tgt.n_vertices)
    if proxy_above is not None and max(src.n_vertices, tgt.n_vertices) > proxy_above:  # as match_proxy
        ps, pt, _ = proxies(src, tgt, proxy_vertices, proxy_above, proxy_shared, n_jobs)
        bs, bt = match_bases(ps.mesh if ps else src, pt.mesh if pt else tgt, k, proxy_above=None, **common)
        return lift_basis(bs, ps, src), lift_basis(bt, pt, tgt)
    # As the pipeline's sides: the bases of the denoised copies, the thinner on its offset copy when they differ by a
    # layer (given bases are used as they are).
    on = layer["mesh"] if isinstance(layer, dict) else None  # a recorded layer, put on exactly as the match put it
    source_basis, target_basis = (None if on == "source" else source_basis), (None if on == "target" else target_basis)
    cs, ct = (denoised(src, denoise) if source_basis is None else src), (denoised(tgt, denoise) if target_basis is None else tgt)
    if on is not None:
        cs, ct = (offset_copy(cs, layer["thickness"]), ct) if on == "source" else (cs, offset_copy(ct, layer["thickness"]))
    bs, bt = unit_bases(cs, ct, k, source_basis, target_basis, n_jobs, laplacian_weights, cache_dir)
    if layer == "auto" and source_basis is None and target_basis is None:
        bs, bt = layer_bases(bs, bt, cs, ct, k, laplacian_weights, cache_dir)
    return bs, bt
