"""Type stub of the compiled soil kernel (rtdsst._soil_kernel); see rtdsst.kernel."""

from typing import Literal

import numpy as np
import numpy.typing as npt

class UnstableSystemWarning(RuntimeWarning):
    """The discrete system has spectral radius >= 1: its response does not decay."""

class StateSpaceKernel:
    """Discrete-time linear state-space model stepped in C++ (see rtdsst.kernel)."""

    def __init__(
        self,
        A: npt.ArrayLike,
        B: npt.ArrayLike,
        C: npt.ArrayLike,
        D: npt.ArrayLike | None,
        dt: float,
        method: Literal["zoh", "foh"] = "zoh",
        *,
        on_unstable: Literal["warn", "raise"] = "warn",
        modal: bool | None = None,
        diagonalize: bool = False,
    ) -> None: ...
    @staticmethod
    def from_discrete(
        Ad: npt.ArrayLike,
        Bd: npt.ArrayLike,
        Cd: npt.ArrayLike,
        Dd: npt.ArrayLike | None,
        dt: float,
        *,
        on_unstable: Literal["warn", "raise"] = "warn",
        modal: bool | None = None,
        diagonalize: bool = False,
    ) -> StateSpaceKernel: ...
    def step(self, u: npt.ArrayLike) -> npt.NDArray[np.float64]: ...
    def step_into(self, u: npt.ArrayLike, y_out: npt.NDArray[np.float64]) -> None: ...
    def run(self, U: npt.ArrayLike) -> npt.NDArray[np.float64]: ...
    def reset(self, x0: npt.ArrayLike | None = None) -> None: ...
    @property
    def state(self) -> npt.NDArray[np.float64]: ...
    @state.setter
    def state(self, value: npt.ArrayLike) -> None: ...
    @property
    def n_states(self) -> int: ...
    @property
    def n_inputs(self) -> int: ...
    @property
    def n_outputs(self) -> int: ...
    @property
    def dt(self) -> float: ...
    @property
    def method(self) -> Literal["zoh", "foh", "discrete"]: ...
    @property
    def modal(self) -> bool: ...
    @property
    def diagonalized(self) -> bool: ...
    @property
    def modal_condition(self) -> float: ...
    @property
    def spectral_radius(self) -> float: ...
    @property
    def Ad(self) -> npt.NDArray[np.float64]: ...
    @property
    def Bd(self) -> npt.NDArray[np.float64]: ...
    @property
    def Cd(self) -> npt.NDArray[np.float64]: ...
    @property
    def Dd(self) -> npt.NDArray[np.float64]: ...
