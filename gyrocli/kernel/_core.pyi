import numpy as np
from numpy.typing import NDArray

# The contract's structs as numpy dtypes (gyrocli/kernel/contract.h).
PARAMS_DTYPE: np.dtype
STATE_DTYPE: np.dtype
TRACE_DTYPE: np.dtype
# Every constant and enum value of contract.h, by name (NTHETA, STATUS_OK, S_THETA, NS, ...).
CONSTANTS: dict[str, int]

def simulate(
    p: np.ndarray,
    exo: NDArray[np.float64],
    noise: NDArray[np.float64],
    state: NDArray[np.float64],
    gamma: NDArray[np.float64],
    trace: NDArray[np.float64],
    decimate: int,
) -> tuple[int, int, float]: ...
def simulate_batch(
    p: np.ndarray,
    exo: NDArray[np.float64],
    noise: NDArray[np.float64],
    state: NDArray[np.float64],
    gamma: NDArray[np.float64],
    trace: NDArray[np.float64],
    decimate: int,
    block: int = ...,
) -> tuple[NDArray[np.intc], NDArray[np.intp], float]: ...

DEFAULT_BLOCK: int

def simulate_ekf(
    p: np.ndarray,
    exo: NDArray[np.float64],
    noise: NDArray[np.float64],
    state: NDArray[np.float64],
    cov: NDArray[np.float64],
    trace: NDArray[np.float64],
    decimate: int,
) -> tuple[int, int, float]: ...
def fit_sensitivities(
    q: NDArray[np.float64],
    u: NDArray[np.float64],
    umid: NDArray[np.float64],
    dt: float,
    v: NDArray[np.float64],
    sv: NDArray[np.float64],
) -> None: ...
