"""How face analysis trained on real photos reads the synthetic renders (``python -m data_synth.measure``).

On ``n`` realistic renders (yaw within +-40 degrees by default) this measures:

* dlib's HOG detector: detection rate, and the 68-point NME of its landmarks against the true
  ``detector_like`` landmarks, normalised by the true outer-eye-corner distance
  (:func:`fxlab.landmarks.nme`);
* MediaPipe's Face Landmarker (``fxlab.landmarks`` backend ``"mediapipe"``): detection rate, and
  the Pearson r over the faces between its blendshape scores and the true ICT weights, for every
  ICT shape with an ARKit name (``X_L`` -> ``XLeft``: both use the subject's side) whose true
  weight varies, plus the pooled pairs of :data:`KEY_SHAPES` (mean of both sides);
* the Mitsuba render time per face (wall and CPU);
* the *reader's bound*: the same Pearson r when MediaPipe's blendshape network is given the true
  projected 478 points (:func:`true_point_scores`, the model's MediaPipe correspondence) instead of
  its own landmarks: the r of a look that MediaPipe's landmarker read perfectly. Its landmark errors
  can still add or remove a little correlation (on seed 0's 100 faces jawOpen reads 0.84 from the
  renders, 0.81 from the true points), but where the bound is far below a target, the gap lies in
  how the network reads the faces' shapes (identity, expression sampling), not in the render.
  :func:`reader_bound` computes it without rendering;
* the reader's *response* to one pure expression (:func:`paired_response`, ``--paired``): each face
  rendered neutral and with only the given weights, read from the renders and from the true
  points; the per-face difference is free of the identity's offset, and
  :func:`summarise_paired` sets it against the neutral scores' spread over the faces (what limits r)
  and gives the share of the true points' response that the renders keep.

Faces are drawn exactly as a dataset's (:func:`data_synth.sampler.sample_face` from
:func:`data_synth.sampler.face_rng` ``(seed, i)``), so face ``i`` here is ``face_i`` of a dataset
with the same seed and settings.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

import fxlab
from fxlab.core.errors import FxlabError
from fxlab.core.io import write_json
from fxlab.landmarks import detect_landmarks, nme

from fxlab.landmarks.mediapipe_backend import BLENDSHAPE_NAMES, get_landmarker
from fxlab.model.correspondence import load_correspondence

from .landmarks import landmark_ground_truth
from .render import DEFAULT_SPP, FaceRenderer, RenderSettings, posed_geometry
from .sampler import SamplerSettings, face_rng, sample_face

#: The shapes the issue's targets name: reported name -> (ICT names, ARKit names), each averaged.
KEY_SHAPES = {
    "jawOpen": (("jawOpen",), ("jawOpen",)),
    "mouthSmile": (("mouthSmile_L", "mouthSmile_R"), ("mouthSmileLeft", "mouthSmileRight")),
    "eyeBlink": (("eyeBlink_L", "eyeBlink_R"), ("eyeBlinkLeft", "eyeBlinkRight")),
    "browInnerUp": (("browInnerUp_L", "browInnerUp_R"), ("browInnerUp",)),
    "mouthPucker": (("mouthPucker",), ("mouthPucker",)),
}


#: Bins of the absolute yaw (degrees, [lo, hi)) of the NME medians by head turn.
YAW_BINS = ((0, 20), (20, 30), (30, 45))

#: The brow points (68-point scheme, both sides averaged) of :func:`brow_heights`.
BROW_POINTS = {"inner": (21, 22), "middle": (19, 24), "outer": (17, 26)}


def brow_heights(points):
    """How high the brows sit above the eyes: inner / middle / outer brow (:data:`BROW_POINTS`).

    Each height is measured along the face's up direction (perpendicular to the line through
    the two eye centres, the means of points 36, 39 and 42, 45) from the eyes' midpoint, over
    the distance from there to the mouth (inner-lip points 62, 66): a ratio that in-plane
    rotation, scale and moderate yaw leave alone, so photos and renders compare.

    Parameters
    ----------
    points : (68, 2) landmarks, pixels (a detector's, or the true ones).

    Returns
    -------
    dict ``inner``, ``middle``, ``outer`` -> float (dimensionless).
    """
    P = np.asarray(points, float)[:, :2]
    if P.shape != (68, 2):
        raise FxlabError(f"brow_heights takes (68, 2) landmarks, got {P.shape}")
    right, left = P[[36, 39]].mean(0), P[[42, 45]].mean(0)
    axis = (left - right) / np.linalg.norm(left - right)
    up = np.array([axis[1], -axis[0]])  # image y points down
    eyes = 0.5 * (right + left)
    span = float(np.dot(eyes - P[[62, 66]].mean(0), up))
    return {k: float(np.dot(P[list(ix)].mean(0) - eyes, up) / span) for k, ix in BROW_POINTS.items()}


def key_values(weights, *, arkit=False):
    """:data:`KEY_SHAPES` name -> the mean of its shapes in ``weights`` (name -> value): the ICT
    names (true weights), or with ``arkit`` the ARKit names (MediaPipe's scores); nan where missing."""
    return {k: float(np.mean([weights.get(n, np.nan) for n in names[1 if arkit else 0]]))
            for k, names in KEY_SHAPES.items()}


def arkit_name(ict_name):
    """The ARKit (MediaPipe) name of an ICT-FaceKit blendshape (``mouthSmile_L`` -> ``mouthSmileLeft``)."""
    if ict_name.endswith("_L"):
        return ict_name[:-2] + "Left"
    if ict_name.endswith("_R"):
        return ict_name[:-2] + "Right"
    return ict_name


def pearson(a, b):
    """Pearson r of two 1-D samples (nan when either is constant or fewer than 3 values)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 3 or np.std(a) < 1e-9 or np.std(b) < 1e-9:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def true_point_scores(camera, vertices_cam, corr, landmarker=None):
    """MediaPipe's 52 blendshape scores for the true projected 478 points of a face.

    Parameters
    ----------
    camera : :class:`fxlab.camera.Camera` of the face.
    vertices_cam : (N, 3) posed vertices in the camera frame, mm.
    corr : the model's ``"mediapipe478"`` :class:`fxlab.model.correspondence.SurfaceCorrespondence`.
    landmarker : MediaPipe landmarker (default :func:`fxlab.landmarks.mediapipe_backend.get_landmarker`).

    Returns
    -------
    dict ARKit name -> score in [0, 1].
    """
    lm = landmarker or get_landmarker()
    pts = camera.project_camera(corr.points(vertices_cam))
    return dict(zip(BLENDSHAPE_NAMES, (float(v) for v in lm.blendshapes(pts))))


def reader_bound(n=100, seed=0, size=512, *, yaw=(-40.0, 40.0), model=None, start=0):
    """Records of :func:`measure_faces`'s faces with only ``truth`` and ``true_points`` (no render).

    ``true_points`` are :func:`true_point_scores`; :func:`summarise` turns them into ``r_key_true_points``.
    Also gives ``true_points_neutral``: the same face with every expression weight 0 (what the
    network reads from the identity alone).
    """
    model = fxlab.load_model() if model is None else model
    corr = load_correspondence("mediapipe478", model)
    st = SamplerSettings(yaw=tuple(yaw), appearance=False)
    out = []
    for i in range(start, start + n):
        p = sample_face(model, face_rng(seed, i), size, settings=st)
        rec = {"index": i, "expression": p.expression,
               "truth": {nm: float(b) for nm, b in zip(model.expression_names, p.beta)}}
        for key, beta in (("true_points", p.beta), ("true_points_neutral", np.zeros_like(p.beta))):
            V = posed_geometry(model, p.camera, p.alpha, beta, normals=False)
            rec[key] = true_point_scores(p.camera, V, corr)
        out.append(rec)
    return out


def paired_response(weights, n=10, seed=0, size=512, *, spp=None, yaw=(-40.0, 40.0), model=None,
                    renderer=None, start=0):
    """How much of one pure expression MediaPipe reads on the renders, against the true points.

    Each of :func:`measure_faces`'s faces (its identity, look, pose and lighting) is rendered twice:
    with a zero expression and with only ``weights``. Both renders are read by MediaPipe's landmarker
    and blendshape network, and both true 478-point sets by the network alone
    (:func:`true_point_scores`). The difference of a pair is the reader's response to the
    expression on that face, free of the identity's offset; :func:`summarise_paired` compares it
    with the spread of the neutral scores over the faces, which is what limits a Pearson r.

    Parameters
    ----------
    weights : dict ICT name -> weight in [0, 1] (e.g. ``{"browInnerUp_L": 0.8, "browInnerUp_R": 0.8}``).
    n, seed, start, size, spp, yaw, model, renderer : as :func:`measure_faces`.

    Returns
    -------
    list of dict, one per face: ``index``, ``render`` and ``true_points``, each
    ``{"neutral": {ARKit name -> score}, "expressed": {...}}``; ``render`` is None where the
    landmarker found no face in either image.
    """
    model = fxlab.load_model() if model is None else model
    unknown = sorted(set(weights) - set(model.expression_names))
    if unknown:
        raise FxlabError(f"paired_response: unknown blendshape name(s) {unknown}; use the model's "
                         "expression_names (ICT names such as browInnerUp_L)")
    corr = load_correspondence("mediapipe478", model)
    lmk = get_landmarker()
    r = renderer or FaceRenderer(model, RenderSettings(spp=DEFAULT_SPP if spp is None else int(spp)))
    st = SamplerSettings(yaw=tuple(yaw))
    expressed = model.expression_vector(**weights)
    out = []
    for i in range(start, start + n):
        p0 = sample_face(model, face_rng(seed, i), size, settings=st)
        rec = {"index": i, "render": {}, "true_points": {}}
        for key, beta in (("neutral", np.zeros_like(p0.beta)), ("expressed", expressed)):
            p = p0.with_expression(beta, key)
            res = r.render(p)
            rec["true_points"][key] = true_point_scores(p.camera, res.vertices_cam, corr, lmk)
            if rec["render"] is None:
                continue
            try:  # the same reading as measure_faces (the largest face)
                det = detect_landmarks(np.round(res.image * 255).astype(np.uint8), backend="mediapipe")
            except FxlabError:
                det = None
            if det is not None and det.blendshapes:
                rec["render"][key] = {k: float(v) for k, v in det.blendshapes.items()}
            else:
                rec["render"] = None
        out.append(rec)
    return out


def summarise_paired(records, name):
    """The response of :func:`paired_response` records for one :data:`KEY_SHAPES` name.

    Returns
    -------
    dict ``render`` and ``true_points`` -> {``neutral_mean``, ``neutral_sd`` (over the faces),
    ``response_mean``, ``response_sd`` (expressed minus neutral, per face), ``separation``
    (response mean over the pooled sd of the neutral and expressed scores: the larger, the higher
    the r a mixture of neutral and expressed faces can reach), ``n``}; ``followed``: the mean
    response on the renders over that on the true points.
    """
    out = {}
    for src in ("render", "true_points"):
        rs = [r[src] for r in records if r[src]]
        if not rs:
            out[src] = None
            continue
        neu = np.array([key_values(x["neutral"], arkit=True)[name] for x in rs])
        exp = np.array([key_values(x["expressed"], arkit=True)[name] for x in rs])
        d = exp - neu
        pooled = np.sqrt(0.5 * (neu.var() + exp.var()))
        out[src] = {"neutral_mean": float(neu.mean()), "neutral_sd": float(neu.std()),
                    "response_mean": float(d.mean()), "response_sd": float(d.std()),
                    "separation": float(d.mean() / pooled) if pooled > 0 else float("nan"), "n": len(rs)}
    if out.get("render") and out.get("true_points") and out["true_points"]["response_mean"] != 0:
        out["followed"] = out["render"]["response_mean"] / out["true_points"]["response_mean"]
    return out


def measure_faces(n=20, seed=0, size=512, *, spp=None, yaw=(-40.0, 40.0), dlib=True, mediapipe=True,
                  model=None, renderer=None, start=0, appearance=True, depth_of_field=0.0):
    """Render ``n`` realistic faces and run the detectors on them.

    Parameters
    ----------
    n, seed, start : faces ``start .. start + n - 1`` of dataset seed ``seed``.
    size : image width = height, pixels.
    spp : samples per pixel (default :data:`data_synth.render.DEFAULT_SPP`).
    yaw : (lo, hi) degrees.
    dlib, mediapipe : which detectors to run (``fxlab.landmarks.detect_landmarks`` backends).
    model, renderer : reuse a loaded model / :class:`data_synth.render.FaceRenderer`.
    appearance : False renders the old, untextured realistic look (the baseline).
    depth_of_field : chance of a thin-lens depth of field per face (:class:`SamplerSettings`).

    Returns
    -------
    list of dict, one per face: ``index``, ``expression``, ``yaw_deg``, ``render_s``,
    ``render_cpu_s``, ``truth`` (ICT name -> weight), ``dlib`` (``found``, ``nme``, ``brow_heights``;
    then also ``brow_heights_true``, :func:`brow_heights`),
    ``mediapipe`` (``found``, ``blendshapes``, ``nme``), and with ``mediapipe`` ``true_points``
    (:func:`true_point_scores`).
    """
    model = fxlab.load_model() if model is None else model
    corr = load_correspondence("mediapipe478", model) if mediapipe else None
    r = renderer or FaceRenderer(model, RenderSettings(spp=DEFAULT_SPP if spp is None else int(spp)))
    st = SamplerSettings(yaw=tuple(yaw), appearance=bool(appearance), depth_of_field=float(depth_of_field))
    out = []
    for i in range(start, start + n):
        p = sample_face(model, face_rng(seed, i), size, settings=st)
        res = r.render(p)
        lm = landmark_ground_truth(r, r._last_scene, p, res.vertices_cam)
        true = np.asarray(lm["detector_like"], float)
        img = np.round(res.image * 255).astype(np.uint8)
        rec = {"index": i, "expression": p.expression, "yaw_deg": float(p.camera.pose_angles()[0]),
               "dof": (p.appearance or {}).get("dof"),
               "render_s": res.seconds["render"], "render_cpu_s": res.seconds["render_cpu"],
               "truth": {nm: float(b) for nm, b in zip(model.expression_names, p.beta)}}
        if mediapipe:
            rec["true_points"] = true_point_scores(p.camera, res.vertices_cam, corr)
        for name, on in (("dlib", dlib), ("mediapipe", mediapipe)):
            if not on:
                continue
            try:
                det = detect_landmarks(img, backend=name)
                rec[name] = {"found": True, "nme": float(nme(det.points, true)),
                             "blendshapes": dict(det.blendshapes) if det.blendshapes else None}
                if name == "dlib":
                    rec[name]["brow_heights"] = brow_heights(det.points)
                    rec["brow_heights_true"] = brow_heights(true)
            except FxlabError as e:
                rec[name] = {"found": False, "error": str(e)[:200]}
        out.append(rec)
    return out


def summarise(records):
    """Detection rates, NME statistics, blendshape correlations and render times of :func:`measure_faces` records.

    Returns
    -------
    dict with ``n``, ``dlib`` / ``mediapipe`` (``rate``, ``nme_median``, ``nme_mean``,
    ``nme_median_by_yaw``: ``"lo-hi"`` of :data:`YAW_BINS` -> median, None for an empty bin; dlib
    also ``brow_heights_median``, :func:`brow_heights` of its points), ``brow_heights_true_median``
    (the same of the true ``detector_like`` points), ``r_key``
    (:data:`KEY_SHAPES` name -> Pearson r), ``r_key_true_points`` (the same for the network on the
    true points, the reader's bound; where the records have ``true_points``), ``true_points_neutral``
    (``mean`` and ``sd`` of that bound's scores at a zero expression; :func:`reader_bound` records),
    ``r_key_true_points_net`` (the bound's r after subtracting each face's own neutral score: what
    the network's reading of the expression alone gives, without the identity's offset),
    ``r_all`` (ICT name -> r, where the true weight varies), ``render_s_median`` and
    ``render_cpu_s_median`` (rendered records).
    """
    out = {"n": len(records)}
    for name in ("dlib", "mediapipe"):
        rs = [r[name] for r in records if name in r]
        if not rs:
            continue
        found = [x for x in rs if x["found"]]
        e = np.array([x["nme"] for x in found]) if found else np.array([np.nan])
        out[name] = {"rate": len(found) / len(rs), "nme_median": float(np.median(e)), "nme_mean": float(np.mean(e))}
        yaw = np.array([abs(r["yaw_deg"]) for r in records if name in r and r[name]["found"]])
        out[name]["nme_median_by_yaw"] = {
            f"{lo}-{hi}": (float(np.median(e[(yaw >= lo) & (yaw < hi)])) if np.any((yaw >= lo) & (yaw < hi)) else None)
            for lo, hi in YAW_BINS}
        bh = [x["brow_heights"] for x in found if "brow_heights" in x]
        if bh:
            out[name]["brow_heights_median"] = {k: float(np.median([b[k] for b in bh])) for k in BROW_POINTS}
    bt = [r["brow_heights_true"] for r in records if "brow_heights_true" in r]
    if bt:
        out["brow_heights_true_median"] = {k: float(np.median([b[k] for b in bt])) for k in BROW_POINTS}
    mp = [r for r in records if r.get("mediapipe", {}).get("found") and r["mediapipe"].get("blendshapes")]
    if mp:
        truth = [key_values(r["truth"]) for r in mp]
        read = [key_values(r["mediapipe"]["blendshapes"], arkit=True) for r in mp]
        out["r_key"] = {k: pearson([t[k] for t in truth], [s[k] for s in read]) for k in KEY_SHAPES}
        allr = {}
        for nm in mp[0]["truth"]:
            a = arkit_name(nm)
            if a not in mp[0]["mediapipe"]["blendshapes"]:
                continue
            t = [r["truth"][nm] for r in mp]
            if np.ptp(t) < 0.05:
                continue
            allr[nm] = pearson(t, [r["mediapipe"]["blendshapes"][a] for r in mp])
        out["r_all"] = allr
    tp = [r for r in records if "true_points" in r]
    if tp:
        truth = [key_values(r["truth"]) for r in tp]
        read = [key_values(r["true_points"], arkit=True) for r in tp]
        out["r_key_true_points"] = {k: pearson([t[k] for t in truth], [s[k] for s in read]) for k in KEY_SHAPES}
        if all("true_points_neutral" in r for r in tp):
            neu = [key_values(r["true_points_neutral"], arkit=True) for r in tp]
            out["true_points_neutral"] = {k: {"mean": float(np.mean([x[k] for x in neu])),
                                              "sd": float(np.std([x[k] for x in neu]))} for k in KEY_SHAPES}
            out["r_key_true_points_net"] = {k: pearson([t[k] for t in truth], [s[k] - z[k] for s, z in zip(read, neu)])
                                            for k in KEY_SHAPES}
    if all("render_s" in r for r in records):
        out["render_s_median"] = float(np.median([r["render_s"] for r in records]))
        out["render_cpu_s_median"] = float(np.median([r["render_cpu_s"] for r in records]))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m data_synth.measure", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--spp", type=int, default=None)
    ap.add_argument("--records", default=None, help="also write the per-face records (JSON)")
    ap.add_argument("--old-look", action="store_true", help="the untextured look of earlier versions (baseline)")
    ap.add_argument("--dof", type=float, default=0.0, help="chance of a thin-lens depth of field per face")
    ap.add_argument("--bound-only", action="store_true",
                    help="no render: only the reader's bound (MediaPipe's blendshape network on the true points)")
    ap.add_argument("--paired", default=None, metavar="NAME=W[,NAME=W]",
                    help="render each face neutral and with only these ICT weights, and print the reader's "
                         "response (e.g. browInnerUp_L=0.8,browInnerUp_R=0.8)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    if a.paired:
        try:
            w = {k: float(v) for k, v in (x.split("=") for x in a.paired.split(","))}
        except ValueError as e:
            raise FxlabError(f"--paired takes NAME=W[,NAME=W] (ICT names, weights in [0, 1]), got {a.paired!r}") from e
        rec = paired_response(w, a.n, a.seed, a.size, spp=a.spp)
        s = {k: summarise_paired(rec, k) for k in KEY_SHAPES}
        s["wall_s"] = time.perf_counter() - t0
        if a.records:
            write_json(a.records, rec)
        print(json.dumps(s, indent=1))
        return 0
    if a.bound_only:
        rec = reader_bound(a.n, a.seed, a.size)
    else:
        rec = measure_faces(a.n, a.seed, a.size, spp=a.spp, appearance=not a.old_look, depth_of_field=a.dof)
    s = summarise(rec)
    s["wall_s"] = time.perf_counter() - t0
    if a.records:
        write_json(a.records, rec)
    print(json.dumps(s, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
