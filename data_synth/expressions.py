"""Plausible facial expressions as combinations of named ICT-FaceKit (ARKit-style) blendshapes.

Each preset is a dict of blendshape weights in [0, 1] at full intensity. :func:`sample_expression`
scales a preset by a random intensity, jitters each weight, makes the two sides slightly unequal,
adds a few small random weights of other shapes, and clips to [0, 1].
"""
from __future__ import annotations

import numpy as np

from fxlab.core.errors import InvalidInputError


def _both(name, w):
    return {f"{name}_L": w, f"{name}_R": w}


def _mirror(preset):
    out = {}
    for k, w in preset.items():
        if k.endswith("_L"):
            k = k[:-2] + "_R"
        elif k.endswith("_R"):
            k = k[:-2] + "_L"
        elif k in ("jawLeft", "mouthLeft"):
            k = k.replace("Left", "Right")
        elif k in ("jawRight", "mouthRight"):
            k = k.replace("Right", "Left")
        out[k] = w
    return out


#: Expression presets: name -> {blendshape: weight at full intensity}.
PRESETS = {
    "neutral": {},
    "smile": {**_both("mouthSmile", 0.85), **_both("cheekSquint", 0.4), **_both("eyeSquint", 0.25),
              **_both("cheekRaiser", 0.3)},
    "open_smile": {**_both("mouthSmile", 0.8), **_both("cheekSquint", 0.35), "jawOpen": 0.35,
                   **_both("mouthLowerDown", 0.35), **_both("mouthUpperUp", 0.25)},
    "surprise": {**_both("browInnerUp", 0.85), **_both("browOuterUp", 0.8), **_both("eyeWide", 0.6),
                 "jawOpen": 0.5, "mouthFunnel": 0.2},
    "anger": {**_both("browDown", 0.85), **_both("eyeSquint", 0.45), **_both("noseSneer", 0.35),
              **_both("mouthPress", 0.45), **_both("mouthFrown", 0.3)},
    "open_mouth": {"jawOpen": 0.8, **_both("mouthLowerDown", 0.3)},
    "disgust": {**_both("noseSneer", 0.85), **_both("mouthUpperUp", 0.6), **_both("browDown", 0.35),
                **_both("cheekSquint", 0.3), **_both("mouthFrown", 0.25), "mouthShrugLower": 0.3},
    "sadness": {**_both("browInnerUp", 0.7), **_both("mouthFrown", 0.65), "mouthShrugLower": 0.4,
                **_both("browDown", 0.15)},
    "fear": {**_both("browInnerUp", 0.8), **_both("eyeWide", 0.7), **_both("mouthStretch", 0.6),
             "jawOpen": 0.25},
    "pucker": {"mouthPucker": 0.85, "mouthFunnel": 0.3},
    "smirk_left": {"mouthSmile_L": 0.85, "cheekSquint_L": 0.45, "mouthLeft": 0.3, "eyeSquint_L": 0.2},
    "wink_left": {"eyeBlink_L": 1.0, "cheekSquint_L": 0.35, "mouthSmile_L": 0.4},
    "brow_raise_left": {"browOuterUp_L": 0.9, "browInnerUp_L": 0.5, "eyeWide_L": 0.3},
    "jaw_left": {"jawLeft": 0.6, "jawOpen": 0.3, "mouthLeft": 0.3},
    "sneer_left": {"noseSneer_L": 0.8, "mouthUpperUp_L": 0.6, "cheekSquint_L": 0.3},
    "blink": {**_both("eyeBlink", 1.0)},
}
for _name in [n for n in PRESETS if n.endswith("_left")]:
    PRESETS[_name[:-5] + "_right"] = _mirror(PRESETS[_name])
del _name

#: Shapes never given random extra weight (eye gaze and pupils are left alone).
_NO_NOISE_PREFIXES = ("PupilDilate", "eyeLook")


def preset_vector(model, name, intensity=1.0):
    """The blendshape vector (M,) of preset ``name`` at ``intensity`` (clipped to [0, 1])."""
    if name not in PRESETS:
        raise InvalidInputError(f"unknown expression preset {name!r}; choose from {', '.join(PRESETS)}")
    b = model.expression_vector(**PRESETS[name]) * float(intensity)
    return np.clip(b, 0.0, 1.0)


def sample_expression(model, rng, *, presets=None, intensity=(0.45, 1.0), jitter=0.15,
                      asymmetry=0.25, n_noise=6, noise_max=0.12):
    """Draw a plausible expression.

    Parameters
    ----------
    model : MorphableModel with blendshape expressions (ICT names).
    rng : numpy.random.Generator.
    presets : sequence of preset names to choose from (default all of :data:`PRESETS`).
    intensity : (lo, hi) uniform range of the preset's overall intensity.
    jitter : relative uniform jitter of each weight.
    asymmetry : maximum relative reduction of one side's ``_L``/``_R`` weights.
    n_noise, noise_max : that many other shapes get a uniform weight in [0, noise_max].

    Returns
    -------
    beta : (M,) float64 in [0, 1].
    name : str, the preset drawn.
    """
    names = list(PRESETS) if presets is None else list(presets)
    name = names[int(rng.integers(len(names)))]
    s = rng.uniform(*intensity)
    beta = preset_vector(model, name, 1.0) * s
    beta *= 1.0 + rng.uniform(-jitter, jitter, beta.shape)
    side = "_L" if rng.random() < 0.5 else "_R"
    cut = 1.0 - rng.uniform(0.0, asymmetry)
    for i, n in enumerate(model.expression_names):
        if n.endswith(side):
            beta[i] *= cut
    free = [i for i, n in enumerate(model.expression_names)
            if beta[i] == 0 and not n.startswith(_NO_NOISE_PREFIXES)]
    if free and n_noise > 0:
        pick = rng.choice(free, size=min(n_noise, len(free)), replace=False)
        beta[pick] = rng.uniform(0.0, noise_max, len(pick))
    return np.clip(beta, 0.0, 1.0), name
