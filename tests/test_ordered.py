"""mpc_muscle._ordered.dot: the left-to-right sum the generated C repeats (issue 26 item 1)."""

from __future__ import annotations

import numpy as np

from mpc_muscle._ordered import dot


def test_dot_adds_left_to_right_with_one_rounding_per_operation():
    # 1e16 + 1 rounds away, then - 1e16 leaves 0; another order (or a fused multiply-add) gives 1
    assert dot([1e16, 1.0, -1e16], [1.0, 1.0, 1.0]) == 0.0
    assert dot([1e16, -1e16, 1.0], [1.0, 1.0, 1.0]) == 1.0
    # a * b rounded before the add: fma(a, a, -c) would keep the low bits of a * a
    a = 1.0 + 2.0 ** -30
    c = a * a
    assert dot([a, 1.0], [a, -c]) == 0.0


def test_dot_equals_a_python_loop_on_random_vectors():
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 4, 7, 33):
        a, b = rng.normal(size=(2, n)) * 10.0 ** rng.integers(-8, 8, size=(2, n))
        t = 0.0
        for i in range(n):
            t = t + float(a[i]) * float(b[i])
        assert dot(a.tolist(), b.tolist()) == t
