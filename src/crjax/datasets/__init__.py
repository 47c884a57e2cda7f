"""Datasets and their labels: the remote query grid and its ground truth (`grid`),
collision-replay labels (`replay`), imported scenes in a dataset (`own_scenes`), and the
chunked, resumable dataset on disk (`dataset`, `crjax data`)."""
