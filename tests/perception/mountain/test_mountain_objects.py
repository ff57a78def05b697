"""Point clouds -> object centres (perception.mountain.objects)."""

from __future__ import annotations

import numpy as np


def test_object_centres_of_a_3d_point_cloud():
    from calgraph.datasets.cluster_synth import make_blobs
    from calgraph.perception.mountain import object_centers

    d = make_blobs(n_clusters=5, dim=3, n_per_cluster=150, seed=4)
    res = object_centers(2.0 * d.points + [1.0, -3.0, 0.5])  # metres, offset world frame
    truth = 2.0 * d.centers + [1.0, -3.0, 0.5]
    assert res.centers_m.shape == (5, 3)
    assert np.linalg.norm(truth[:, None] - res.centers_m[None], axis=2).min(axis=1).max() < 0.03
    # every point of a blob gets the label of that blob's centre
    for i in range(5):
        j = np.argmin(np.linalg.norm(res.centers_m - truth[i], axis=1))
        assert np.mean(res.labels[d.labels == i] == j) > 0.99
