"""Seeded randomness and exact discretisation of linear systems driven by white noise.

Every random stream of the world is a `numpy.random.Generator` derived from the lab's seed and a label
(`"chamber"`, `"probe:lockin1"`, ...), so a run is reproducible from its seed whatever else is simulated.

`LinearStepper` advances `ds/dt = M s + b + w(t)` (w white, intensity `E[w wᴴ] = Qc δ`) exactly over any
step h: the transition `e^{Mh}`, the input term and the noise covariance come from one matrix exponential
of Van Loan's block matrix, cached per (M, b, Qc, h) so a fixed sample rate reuses one factorisation.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

_SQRT_HALF = math.sqrt(0.5)
_PADE6 = (1.0, 0.5, 5 / 44, 1 / 66, 1 / 792, 1 / 15840, 1 / 665280)


def expm(a: np.ndarray) -> np.ndarray:
    """e^a of a small matrix: Padé [6/6] after scaling to ‖a‖₁ ≤ 1/2, then squaring (error ~1e-15).

    Used instead of scipy.linalg.expm, whose LAPACK calls on tiny matrices can take 1000× longer when
    a multi-threaded BLAS competes for a busy machine's cores.
    """
    n = a.shape[0]
    norm = float(np.abs(a).sum(axis=0).max())
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    x = a / 2.0**s
    eye = np.eye(n, dtype=a.dtype)
    x2 = x @ x
    x4 = x2 @ x2
    u = x @ (_PADE6[1] * eye + _PADE6[3] * x2 + _PADE6[5] * x4)
    v = _PADE6[0] * eye + _PADE6[2] * x2 + _PADE6[4] * x4 + _PADE6[6] * (x4 @ x2)
    e = np.linalg.solve(v - u, v + u)
    for _ in range(s):
        e = e @ e
    return e


def seeded_rng(seed: int, label: str) -> np.random.Generator:
    """A generator determined by the lab seed and a label (stable across processes and Python versions)."""
    return np.random.Generator(
        np.random.PCG64(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, zlib.crc32(label.encode())]))
    )


class _Step:
    """The exact discrete map over one step: s' = phi @ s + gamma + chol @ ξ. For a complex system ξ is
    circular, (a + i b)/√2 with a, b standard normal, drawn as one real vector [a, b] that `noise`
    (= [chol, i·chol]/√2) maps in one product."""

    __slots__ = ("chol", "gamma", "noise", "phi")

    def __init__(self, phi: np.ndarray, gamma: np.ndarray, chol: np.ndarray | None, complex_: bool = False) -> None:
        self.phi, self.gamma, self.chol = phi, gamma, chol
        self.noise = None
        if chol is not None:
            self.noise = np.hstack([chol, 1j * chol]) * _SQRT_HALF if complex_ else chol


def _psd_factor(cov: np.ndarray) -> np.ndarray | None:
    """A matrix L with L Lᴴ = cov (cov Hermitian PSD, possibly singular); None if cov is zero."""
    cov = 0.5 * (cov + cov.conj().T)
    if not np.any(cov):
        return None
    w, v = np.linalg.eigh(cov)
    w = np.clip(w, 0.0, None)
    return v * np.sqrt(w)


class LinearStepper:
    """Exact steps of a linear system with constant input and white noise, cached by step length."""

    def __init__(self, m: np.ndarray, b: np.ndarray, qc: np.ndarray | None, *, max_cache: int = 64) -> None:
        self.m = np.asarray(m)
        self.b = np.asarray(b)
        self.qc = None if qc is None or not np.any(qc) else np.asarray(qc)
        self.complex = np.iscomplexobj(self.m) or np.iscomplexobj(self.b) or np.iscomplexobj(self.qc)
        self._cache: dict[float, _Step] = {}
        self._max_cache = max_cache

    def _build(self, h: float) -> _Step:
        n = self.m.shape[0]
        dtype = complex if self.complex else float
        # Augmented state [s, 1] carries the constant input b.
        a = np.zeros((n + 1, n + 1), dtype=dtype)
        a[:n, :n] = self.m
        a[:n, n] = self.b
        if self.qc is None:
            e = expm(a * h)
            return _Step(e[:n, :n], e[:n, n], None)
        phi, qd = self._van_loan(a, h)
        return _Step(phi[:n, :n], phi[:n, n], _psd_factor(qd[:n, :n]), self.complex)

    def _van_loan(self, a: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Φ(h) = e^{ah} and Qd(h) = ∫₀ʰ e^{aτ} Qc e^{aᴴτ} dτ from one block exponential (Van Loan) over
        a short step h/2^k, where e^{−ah} cannot overflow, then doubled k times:
        Qd(2h) = Qd(h) + Φ(h) Qd(h) Φ(h)ᴴ, Φ(2h) = Φ(h)²."""
        n, m = a.shape[0], self.m.shape[0]
        norm = float(np.abs(a).sum(axis=0).max()) * h
        k = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
        big = np.zeros((2 * n, 2 * n), dtype=a.dtype)
        big[:n, :n] = -a
        big[:m, n : n + m] = self.qc
        big[n:, n:] = a.conj().T
        e = expm(big * (h / 2**k))
        phi = e[n:, n:].conj().T
        qd = phi @ e[:n, n:]
        for _ in range(k):
            qd = qd + phi @ qd @ phi.conj().T
            phi = phi @ phi
        return phi, qd

    def step(self, s: np.ndarray, h: float, rng: np.random.Generator | None) -> np.ndarray:
        """The state after `h` seconds (h >= 0), with a noise draw from `rng` if the system has noise."""
        if h <= 0:
            return s
        st = self._cache.get(h)  # the exact length first: a fixed sample rate repeats it
        if st is None:
            key = float(f"{h:.12g}")
            st = self._cache.get(key)
            if st is None:
                if len(self._cache) >= self._max_cache:
                    self._cache.clear()
                st = self._cache[key] = self._build(key)
            self._cache[h] = st
        out = st.phi @ s
        out += st.gamma
        if st.noise is not None and rng is not None:
            out += st.noise @ rng.standard_normal(st.noise.shape[1])
        return out
