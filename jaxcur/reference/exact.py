"""The RLS predictor in exact rational arithmetic: what float32 and float64 are measured
against (SPEC §2). A_s = alpha I + sum_a n_a x_a x_a^T with x_a = e_a + e_bias is built from
integer counts and solved by Gauss-Jordan on `fractions.Fraction`s, so nothing rounds, at
any alpha (LAPACK cannot solve A_s at alpha = 1e-12: it is that close to singular).
"""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction

from jaxcur.core.constants import N_ACTIONS

DIM = N_ACTIONS + 1


def matrix(counts: Sequence[int], alpha: Fraction) -> list[list[Fraction]]:
    """A = alpha I + sum_a n_a x_a x_a^T, [7][7]."""
    m = [[alpha if i == j else Fraction(0) for j in range(DIM)] for i in range(DIM)]
    for a in range(N_ACTIONS):
        for i in (a, N_ACTIONS):
            for j in (a, N_ACTIONS):
                m[i][j] += int(counts[a])
    return m


def gauss_jordan(m: list[list[Fraction]]) -> list[list[Fraction]]:
    """Reduces [A | B] (A positive definite, 7 x 7) to [I | A^-1 B]."""
    for k in range(DIM):
        m[k] = [v / m[k][k] for v in m[k]]
        for i in range(DIM):
            if i != k and m[i][k] != 0:
                factor = m[i][k]
                m[i] = [v - factor * p for v, p in zip(m[i], m[k], strict=True)]
    return m


def solve(counts: Sequence[int], b: Sequence[int], alpha: Fraction) -> list[Fraction]:
    """w = A^-1 b for integer label sums b [7] (the bias entry their total)."""
    m = [[*row, Fraction(int(b[i]))] for i, row in enumerate(matrix(counts, alpha))]
    return [row[DIM] for row in gauss_jordan(m)]


def inverse(counts: Sequence[int], alpha: Fraction) -> list[list[Fraction]]:
    """A^-1, [7][7]."""
    m = [
        [*row, *(Fraction(int(i == j)) for j in range(DIM))]
        for i, row in enumerate(matrix(counts, alpha))
    ]
    return [row[DIM:] for row in gauss_jordan(m)]
