"""pacer: preference-conditioned terrain costmaps for ground robots (type stubs)."""

from os import PathLike
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

_Path = Union[str, "PathLike[str]"]
_Cell = Tuple[int, int]

class PacerError(ValueError):
    """Every error pacer reports: bad input (an array's dtype, shape or values, a file, a
    context that does not fit the model) or a failed operation; the message names the
    argument, then gives the CLI's message."""

class Model:
    """A loaded costmap network (the fast CPU inference path)."""

    @staticmethod
    def load(path: Optional[_Path] = None, threads: Optional[int] = None) -> "Model":
        """Loads a model folder (config.json + model.safetensors); None: the shipped
        `models/default` of the checkout the package was built from."""
    @property
    def info(self) -> Dict[str, object]:
        """`path`, `kind` ("match" or "unet"), `parameters`, `threads`, `config` (dict)."""
    def costmap(
        self,
        bev: npt.NDArray[np.uint8],
        context: Union["Context", "EncodedContext"],
        mask: Optional[npt.NDArray[np.bool_]] = None,
    ) -> npt.NDArray[np.float32]:
        """`bev` (H, W, 3) uint8, 256 x 128 native (other 2:1 sizes resized, with a warning);
        `mask` (H, W) bool, True = valid. Returns float32 (H, W) in [0, 1], NaN where masked."""

class Context:
    """Ordered (preferred, other) pairs of terrain patches."""

    def __init__(
        self,
        pairs: Sequence[Tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8]]],
        names: Optional[Sequence[Tuple[str, str]]] = None,
    ) -> None: ...
    @staticmethod
    def from_yaml(path: _Path) -> "Context": ...
    def encode(self, model: Model) -> "EncodedContext":
        """Encodes once for `model`; reuse the result across frames."""
    def inverted(self) -> "Context":
        """The same context with each pair swapped (pacer demo's inverted side)."""
    def pairs(self) -> List[Tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8]]]: ...
    @property
    def names(self) -> List[Tuple[Optional[str], Optional[str]]]: ...
    @property
    def patch_size(self) -> Tuple[int, int]:
        """(height, width) of the patches."""
    def __len__(self) -> int: ...

class EncodedContext:
    """A context encoded for one model (`Context.encode`)."""

class Path:
    """An A* path."""

    @property
    def cells(self) -> npt.NDArray[np.int64]:
        """(N, 2) (row, col) cells, start and goal included."""
    @property
    def cost(self) -> float: ...
    @property
    def length(self) -> float:
        """Length in cells (diagonal steps sqrt 2)."""
    def __len__(self) -> int: ...

def plan(
    costmap: npt.NDArray[np.float32],
    start: _Cell,
    goal: _Cell,
    lam: float = 10.0,
    unknown_cost: Optional[float] = None,
) -> Path:
    """A* as `pacer plan`: step cost = length x (1 + lam x mean cost of its two cells)."""

def to_nav2(
    costmap: npt.NDArray[np.float32],
    path_prefix: _Path,
    max_value: int = 98,
    lethal_above: Optional[float] = None,
    resolution: float = 0.05,
) -> Tuple[str, str]:
    """Writes `{path_prefix}.yaml` + `.pgm` (Nav2 map_server, as `pacer costmap`)."""

def read_costmap(path: _Path) -> npt.NDArray[np.float32]:
    """Reads a `.npy` or a Nav2 `.yaml` (+ `.pgm`) costmap; NaN where unknown."""

class Bev:
    """A BEV view: `rgb` (H, W, 3) uint8, `mask` (H, W) bool, `labels` (H, W) uint16 or None."""

    @property
    def rgb(self) -> npt.NDArray[np.uint8]: ...
    @property
    def mask(self) -> npt.NDArray[np.bool_]: ...
    @property
    def labels(self) -> Optional[npt.NDArray[np.uint16]]: ...

class World:
    """A generated world of real terrain textures with exact labels."""

    @staticmethod
    def generate(
        style: str = "campus",
        seed: int = 0,
        size: Union[int, Tuple[int, int], None] = None,
        split: str = "all",
        resolution: float = 0.05,
        shadows: bool = True,
        terrain: Optional[_Path] = None,
    ) -> "World": ...
    @property
    def rgb(self) -> npt.NDArray[np.uint8]: ...
    @property
    def labels(self) -> npt.NDArray[np.uint16]: ...
    @property
    def legend(self) -> Dict[int, str]: ...
    @property
    def resolution(self) -> float: ...
    def random_pose(self, seed: int = 0) -> Tuple[float, float, float]: ...
    def bev(self, pose: Tuple[float, float, float]) -> Bev: ...

def bev(image: npt.NDArray[np.uint8], camera: _Path) -> Bev:
    """Warps a camera frame into the BEV footprint with a camera YAML, as `pacer bev`."""

class DemoView:
    """The view `pacer demo --seed S` shows, its realistic context and its A* endpoints."""

    @property
    def rgb(self) -> npt.NDArray[np.uint8]: ...
    @property
    def mask(self) -> npt.NDArray[np.bool_]: ...
    @property
    def labels(self) -> npt.NDArray[np.uint16]:
        """Indices into `terrains`."""
    @property
    def terrains(self) -> List[str]: ...
    @property
    def context(self) -> Context: ...
    @property
    def start(self) -> Tuple[int, int]:
        """(row, col) of the robot's cell."""
    @property
    def goal(self) -> Tuple[int, int]:
        """(row, col) of the goal cell."""

def demo_view(seed: int = 0, terrain: Optional[_Path] = None) -> DemoView:
    """The held-out campus view and realistic context of `pacer demo --seed seed`."""
