"""Brute-force mountain function (plain loops), the reference for the mountain-method tests."""

from __future__ import annotations

import math

# ----------------------------------------------------------------------------- brute-force references


def dist(a, b, p):
    return (
        math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b, strict=True)))
        if p == 2
        else sum(abs(x - y) for x, y in zip(a, b, strict=True))
    )


def brute_mountain(points, nodes, alpha, p, q):
    return [sum(math.exp(-alpha * dist(x, n, p) ** q) for x in points) for n in nodes]
