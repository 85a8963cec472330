"""Bridge from this kit's calibrated tactile streams to what diffusion-policy-style learners load.

``observation`` builds the fused visuo-tactile point cloud, ``transforms`` the resolution and
binarization ablations, ``align`` puts tactile streams on the policy clock, ``dataset`` writes
episodes to a zarr ReplayBuffer layout. No training code lives here.
"""
