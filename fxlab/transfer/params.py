"""Parameter transfer: the target's identity, camera, albedo and lighting with the source's expression.

A *fit* is anything with ``camera`` (:class:`fxlab.camera.Camera`), ``alpha`` (K,), ``beta`` (M,)
and optionally ``gamma`` (albedo coefficients) and ``sh_coeffs`` ((9, 3) camera-frame SH
shading): fxlab's sparse fit, its dense fit, or a :class:`FaceParams` made by hand.

Modes (blendshape models keep weights in [0, 1]; PCA expression models are not clipped):

``"replace"`` (default)
    For the transferred expression groups, move the target's expression towards the source's:
    ``beta = beta_T + intensity * (beta_S - beta_T)``. ``intensity = 1`` gives exactly the
    source's weights (the seed's method), ``0`` leaves the target unchanged, values above 1
    exaggerate the difference.
``"relative"``
    Add the source's expression *change* relative to a neutral reference of the source
    (``source_neutral``: the fit of a neutral photo of the same person, or the model's neutral,
    zeros, by default) to the target's own expression:
    ``beta = clip(beta_T + intensity * (beta_S - beta_S_neutral), 0, 1)``. Use it when the target
    is not neutral (a target that already smiles keeps its smile and gains the source's
    change), or when the source person's resting face is itself not the model's neutral.

Groups: ``regions`` picks which blendshapes are transferred, by the ICT/ARKit name prefixes of
:data:`REGION_PREFIXES` (``"brows"``: ``brow*``; ``"eyes"``: ``eye*`` and ``PupilDilate*``;
``"mouth"`` (alias ``"jaw"``): ``jaw*``, ``mouth*``, ``cheek*``, ``nose*``). Blendshapes outside the
chosen groups keep the target's weights. ``regions=None`` transfers all of them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..camera import Camera
from ..core.errors import InvalidInputError
from .options import (MODES, REGION_ALIASES, REGION_CHOICES, REGION_HELP, REGION_PREFIXES,  # noqa: F401  (re-exported)
                      check_options, normalise_regions)


@dataclass
class FaceParams:
    """The parameters of one face in one photo (what a fit returns), as plain arrays.

    Attributes
    ----------
    camera : Camera
    alpha : (K,) float64, identity coefficients (prior N(0, 1)).
    beta : (M,) float64, expression coefficients (blendshape weights in [0, 1] for ICT).
    gamma : (L,) float64 or None, albedo coefficients (None: the model's mean albedo).
    sh_coeffs : (9, 3) float64 or None, SH shading coefficients in the camera frame (None: the
        lighting is unknown, e.g. a sparse-only fit).
    albedo : (N, 3) float64 or None, per-vertex linear RGB albedo if the fit estimated it directly.
    """

    camera: Camera
    alpha: np.ndarray
    beta: np.ndarray
    gamma: Optional[np.ndarray] = None
    sh_coeffs: Optional[np.ndarray] = None
    albedo: Optional[np.ndarray] = None
    meta: dict = field(default_factory=dict)

    @classmethod
    def from_fit(cls, fit, model=None):
        """Normalise any fit object (sparse, dense, :class:`FaceParams`) to :class:`FaceParams`."""
        if isinstance(fit, FaceParams):
            return fit
        try:
            camera, alpha, beta = fit.camera, fit.alpha, fit.beta
        except AttributeError:
            raise InvalidInputError(
                f"{type(fit).__name__} is not a face fit: it needs camera, alpha and beta "
                "attributes (fxlab.fitting.fit_landmarks or fit_dense return one)") from None
        if not isinstance(camera, Camera):
            raise InvalidInputError(f"fit.camera must be a fxlab Camera, got {type(camera).__name__}")
        gamma = getattr(fit, "gamma", None)
        sh = getattr(fit, "sh_coeffs", None)
        albedo = getattr(fit, "albedo", None)
        if callable(albedo):  # a method, not an array
            albedo = None
        alpha = np.asarray(alpha, np.float64).reshape(-1)
        beta = np.asarray(beta, np.float64).reshape(-1)
        if model is not None:
            alpha, beta = model.check_coefficients(alpha, beta)
        return cls(camera=camera, alpha=alpha, beta=beta,
                   gamma=None if gamma is None else np.asarray(gamma, np.float64).reshape(-1),
                   sh_coeffs=None if sh is None else np.asarray(sh, np.float64).reshape(9, 3),
                   albedo=None if albedo is None else np.asarray(albedo, np.float64))

    def with_beta(self, beta):
        """A copy with another expression (camera, identity, colour and lighting shared)."""
        return FaceParams(self.camera, self.alpha, np.asarray(beta, np.float64), self.gamma,
                          self.sh_coeffs, self.albedo, dict(self.meta))


def region_of_blendshape(name):
    """The group (``"brows"``, ``"eyes"``, ``"mouth"``) of a blendshape name, or None."""
    low = name.lower()
    for region, prefixes in REGION_PREFIXES.items():
        if low.startswith(prefixes):
            return region
    return None


def expression_mask(model, regions=None):
    """(M,) bool: which expression coefficients belong to the chosen groups.

    PCA expression models have no named groups: every coefficient is transferred whatever
    ``regions`` says, unless ``regions`` is empty.

    Examples
    --------
    >>> m = fxlab.load_model()                                      # doctest: +SKIP
    >>> [n for n, k in zip(m.expression_names, expression_mask(m, ["brows"])) if k]  # doctest: +SKIP
    ['browDown_L', 'browDown_R', 'browInnerUp_L', 'browInnerUp_R', 'browOuterUp_L', 'browOuterUp_R']
    """
    regs = normalise_regions(regions)
    if model.expression_kind != "blendshape":
        return np.full(model.n_expression, bool(regs))
    return np.array([region_of_blendshape(n) in regs for n in model.expression_names], bool)


def transfer_beta(model, target_beta, source_beta, *, intensity=1.0, regions=None, mode="replace",
                  source_neutral=None):
    """The transferred expression coefficients (M,) (see the module docstring for the modes).

    Parameters
    ----------
    model : MorphableModel
    target_beta, source_beta : (M,) float, the two fits' expressions.
    intensity : float >= 0, how much of the source's expression (or expression change) to apply.
    regions : None or iterable of ``"brows"``, ``"eyes"``, ``"mouth"``.
    mode : ``"replace"`` or ``"relative"``.
    source_neutral : (M,) float, optional; the source's neutral reference for ``"relative"``
        (default zeros, the model's neutral face).

    Returns
    -------
    beta : (M,) float64, clipped to [0, 1] for blendshape models.
    """
    if mode not in MODES:
        raise InvalidInputError(f"unknown transfer mode {mode!r}; choose 'replace' or 'relative'")
    intensity = float(intensity)
    if not np.isfinite(intensity) or intensity < 0:
        raise InvalidInputError(f"intensity must be a finite number >= 0, got {intensity}")
    _, bt = model.check_coefficients(None, target_beta)
    _, bs = model.check_coefficients(None, source_beta)
    sel = expression_mask(model, regions)
    if mode == "replace":
        new = bt + intensity * (bs - bt)
    else:
        _, b0 = model.check_coefficients(None, source_neutral)
        new = bt + intensity * (bs - b0)
    beta = np.where(sel, new, bt)
    if model.expression_kind == "blendshape":
        beta = np.clip(beta, 0.0, 1.0)
    return beta


def transfer_parameters(model, target_fit, source_fit, *, intensity=1.0, regions=None, mode="replace",
                        source_neutral=None):
    """Target identity, camera, albedo and lighting with the source's expression.

    Parameters
    ----------
    model : MorphableModel
    target_fit, source_fit : fits (see the module docstring) of the target and source photos.
    intensity, regions, mode, source_neutral : see :func:`transfer_beta`; ``source_neutral`` may
        also be a fit (its ``beta`` is used).

    Returns
    -------
    FaceParams
        The target's parameters with the transferred ``beta``; ``meta["beta_target"]`` keeps the
        target's own expression.

    Examples
    --------
    >>> new = transfer_parameters(model, fit_t, fit_s, regions=["mouth"])   # doctest: +SKIP
    >>> new.camera is fit_t.camera                                          # doctest: +SKIP
    True
    """
    t = FaceParams.from_fit(target_fit, model)
    s = FaceParams.from_fit(source_fit, model)
    if source_neutral is not None and hasattr(source_neutral, "beta"):
        source_neutral = source_neutral.beta
    beta = transfer_beta(model, t.beta, s.beta, intensity=intensity, regions=regions, mode=mode,
                         source_neutral=source_neutral)
    out = t.with_beta(beta)
    out.meta.update(beta_target=t.beta.copy(), beta_source=s.beta.copy(), mode=mode,
                    intensity=float(intensity), regions=normalise_regions(regions))
    return out
