"""pinnpid.train: PINNs of a plant from its nominal physics and measured data, exported as .pinn.

    python -m pinnpid.train --plant msd|manipulator|FILE.py:NAME [--data FILE.npz] --out OUT.pinn

A user's plant is a ``Plant`` (``plant.py``); measured intervals come from ``load_intervals`` or
``intervals_from_log`` (``measured.py``); ``TrainConfig`` holds every setting (``config.py``).
``python -m pinnpid.train.sweep`` trains one model per physics weight (``--lam-measured-values``) on
measured data and keeps the best on a separate measured log (``sweep.py``, scored by ``select.py``).
``from_onnx`` / ``to_onnx`` (``onnx_io.py``, ``python -m pinnpid.train.onnx_io``) turn an ONNX graph of
dense layers and tanh into a .pinn and back; they import onnx only when called.
"""
from .config import TrainConfig
from .measured import DataError, Intervals, intervals_from_log, load_intervals
from .onnx_io import OnnxError, from_onnx, to_onnx
from .plant import Plant, PlantError, load_plant

__all__ = ["DataError", "Intervals", "OnnxError", "Plant", "PlantError", "TrainConfig", "from_onnx",
           "intervals_from_log", "load_intervals", "load_plant", "to_onnx"]
