import numpy as np

from calgraph.estimation.geometry import umeyama
from calgraph.estimation.mapmerge.hypotheses import kabsch_batch


def test_batched_kabsch_equals_umeyama():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(20, 3, 3))
    B = rng.normal(size=(20, 3, 3))
    T = kabsch_batch(A, B)
    for h in range(20):
        assert np.allclose(T[h], umeyama(A[h], B[h]).T_a_b, atol=1e-10)
