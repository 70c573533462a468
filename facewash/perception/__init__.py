"""facewash.perception: capture -> fused face cloud + 468 3D landmarks in the base frame {B}.

Entry point: ``pipeline.reconstruct(capture, ReconConfig())`` -> ``types.Reconstruction``.
Modules (plain functions on numpy arrays, one concept each):

- ``config``: ``ReconConfig`` (all parameters, documented units);
- ``rgbd``: back-projection, pinhole projection, head crop, grid-binned clouds with normals;
- ``registration``: point-to-plane ICP (Open3D) and its validity checks;
- ``fusion``: voxel accumulation, normals, outlier removal, plane-projection smoothing;
- ``handeye``: joint re-estimation of the hand-eye transform and the model placement;
- ``facemesh``: MediaPipe Face Mesh (468 landmarks) on an RGB image, in OpenCV pixels;
- ``landmarks``: 2D -> 3D lifting on the cloud, best-view choice, multi-view refinement;
- ``pipeline``: ``Fuser`` (incremental registration + fusion) and ``reconstruct``;
- ``evaluate``: accuracy against a simulated capture's ``truth.json``;
- ``synthetic``: ray-cast synthetic captures (tests / benchmarks without the simulator).
"""
