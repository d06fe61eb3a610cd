"""Checkpoints and exported models: one folder format, never unpickled.

Used by training and inference alike, so inference never imports the trainer. The modules, each
above the one before it:

* :mod:`~cc_motiongen.checkpoint.folder`: the format itself: manifest (schema, kind, step,
  size and SHA-256 per file, written last), strict JSON, the staged, atomic folder write;
* :mod:`~cc_motiongen.checkpoint.tensors`: safetensors bytes in and out, unwrapped state dicts;
* :mod:`~cc_motiongen.checkpoint.training`: training checkpoints (progress, RNG states,
  optimizer state), save / retain / list / load;
* :mod:`~cc_motiongen.checkpoint.exported`: ``RUN/model`` export, and ``load_model`` for
  inference (a typed ``LoadedModel``).

Import names from those modules; this package file re-exports nothing.
"""
