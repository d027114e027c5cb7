"""Synthetic ground-truth faces rendered with Mitsuba 3.

* :mod:`data_synth.sampler` draws every parameter of a face from a seed
  (:func:`~data_synth.sampler.sample_face`, :func:`~data_synth.sampler.face_rng`);
* :mod:`data_synth.expressions` holds the named blendshape combinations (smile, surprise, ...);
* :mod:`data_synth.lighting` bakes SH lighting into a Mitsuba environment map;
* :mod:`data_synth.render` builds the Mitsuba scene in the camera frame and renders it
  (``realistic`` or ``exact`` mode) with pixel-exact depth / triangle-id maps;
* :mod:`data_synth.landmarks` gives the 68 ground-truth landmarks (fixed, visibility, contour);
* :mod:`data_synth.dataset` writes a dataset; ``python -m data_synth generate ...`` is its command.

Read a dataset back with :func:`fxlab.data.load_dataset`.
"""
