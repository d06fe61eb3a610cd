"""cc_motiongen.render: seeing the dance.

The decoder latent -> skeleton by motion matching on dance capture (``decode``, ``matching``,
``ik``), BVH export (``bvh_out``) and the MP4 video (``video``); the body measures a
viewer would notice are ``validation/body_beats.py``. The capture it draws on is
``assets/motion_database.npz`` (``database``), built by ``scripts/build_motion_database.py``
from ``../shared/data``.
"""
