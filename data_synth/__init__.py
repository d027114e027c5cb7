"""Synthetic ground-truth faces rendered with Mitsuba 3.

* :mod:`data_synth.sampler` draws every parameter of a face from a seed
  (:func:`~data_synth.sampler.sample_face`, :func:`~data_synth.sampler.face_rng`);
* :mod:`data_synth.expressions` holds the named blendshape combinations (smile, surprise, ...);
* :mod:`data_synth.appearance` draws and paints the realistic look (skin detail over the generic
  albedo, eyebrows, eyelashes, hair, clothing, key light, structured backgrounds, camera effects);
* :mod:`data_synth.lighting` bakes SH lighting into a Mitsuba environment map (plus a sampled key light);
* :mod:`data_synth.render` builds the Mitsuba scene in the camera frame and renders it
  (``realistic`` or ``exact`` mode) with pixel-exact depth / triangle-id maps;
* :mod:`data_synth.landmarks` gives the 68 ground-truth landmarks (fixed, visibility, contour);
* :mod:`data_synth.dataset` writes a dataset; ``python -m data_synth generate ...`` is its command.
* :mod:`data_synth.measure` runs detectors trained on real photos (dlib, MediaPipe) on realistic
  renders; :mod:`data_synth.benchmark` times the renders; :mod:`data_synth.figures` draws them.

Read a dataset back with :func:`fxlab.data.load_dataset`.
"""
