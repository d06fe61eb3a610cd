"""cc_motiongen.render: seeing the dance (docs/render.md).

The decoder latent -> skeleton, the inverse of ``data/mocap.py``'s encoder (``decode``), BVH
export (``bvh_out``), the MP4 video (``video``) and the report's player (``player``). The pose
prior it draws on is ``assets/pose_prior.npz`` (``skeleton``), built once by
``scripts/build_pose_prior.py`` from the CMU takes.
"""
