"""The evaluation protocol (docs/evaluation.md) as ``cc-motiongen evaluate``.

Generator quality, plausibility acceptance and musicality alignment are measured apart, over a
grid of candidate counts, DDIM step counts and guidance scales, with ablations and track- or
style-held-out cross-validation; beside the selection's own scores stand metrics it does not
optimise (Beat Alignment Score, Fréchet distances FID_k / FID_g, diversity Div_k / Div_g), every
figure with n and a bootstrap 95 % interval over phrases. docs/evaluation.md defines them.
"""
