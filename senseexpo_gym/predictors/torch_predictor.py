"""Running the torch networks as :class:`~senseexpo_gym.predictors.base.Predictor`: eager, or exported to ONNX.

* :class:`TorchPredictor` wraps an :class:`~senseexpo_gym.predictors.nets.OccupancyNet`
  (eval mode, ``torch.inference_mode``, optional channels-last, batched).
* Temperature: the networks' ``forward`` returns logits ``z``; a predictor with
  ``temperature=T`` returns ``sigmoid(z / T)`` (``T = 1``: the network's own probabilities).
  ``T`` comes from the constructor, else from the checkpoint's ``extra["temperature"]``, else 1;
  :mod:`senseexpo_gym.research.calibration` fits it (temperature scaling) and
  :mod:`senseexpo_gym.predictors.calibrated` holds the fitted temperatures of the shipped checkpoints.
* :func:`export_onnx` writes the network's *probabilities* graph (with the temperature divided
  into the logits inside the graph) to an ONNX file (optional
  packages ``onnx`` + ``onnxscript``), and :class:`OnnxRuntimePredictor` runs such a file
  with ONNX Runtime (optional package ``onnxruntime``).
* Runtimes (:data:`RUNTIMES`): a checkpoint may have its *logits* graph beside it
  (``name.onnx`` next to ``name.pt``, written by :func:`export_checkpoint_onnx`, recording the
  checkpoint's SHA-256). :meth:`TorchPredictor.from_checkpoint` with ``runtime="auto"`` (the
  default) then runs the network's forward pass with ONNX Runtime when it is installed, and
  with torch otherwise; everything else (temperature, logits, the ``model`` for training and
  calibration) stays the same. The shipped SenseExpoNet-S checkpoints come with their graph,
  because ONNX Runtime runs them 1.5x faster than torch on one CPU thread (31 vs 46 ms per
  256 x 256 window); LaMa-S does not, because ONNX Runtime runs it slower (80 vs 55 ms).
  Probabilities from the two runtimes differ by up to about 2e-5.

Threads: nothing here changes torch's global thread count unless asked (``num_threads``),
because ``torch.set_num_threads`` is process-wide; torch's default (one thread per physical
core) is kept otherwise. On a CPU shared with other busy processes, torch's OpenMP threads
spin at every barrier and 2 threads were measured 20-40x slower than 1 thread; there, pass
``num_threads=1`` or start the process with ``OMP_WAIT_POLICY=PASSIVE``.

Forked workers (``gymnasium.vector.AsyncVectorEnv``'s default on Linux, ``multiprocessing``
with fork): OpenMP is not fork-safe, so a child forked after torch ran a parallel region
deadlocks at its first parallel op. Importing this module registers an at-fork hook that
makes torch single-threaded in every forked child, which is also what a pool of env
workers wants.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import io
import logging
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch
from torch import nn

from senseexpo_gym.atomic import atomic_write_bytes, content_sha256
from senseexpo_gym.errors import ConfigError, MapNotFoundError, PredictorError
from senseexpo_gym.predictors.base import Predictor, check_prediction
from senseexpo_gym.predictors.checkpoint import checkpoint_temperature, load_checkpoint
from senseexpo_gym.predictors.nets import OccupancyNet


def as_window_batch(windows: object, channels: int, name: str) -> np.ndarray:
    """``windows`` as a C-contiguous float32 (N, channels, H, W) array, or a :class:`PredictorError` saying why not."""
    if not isinstance(windows, np.ndarray):
        raise PredictorError(f"predictor {name!r}: windows must be a numpy array, got {type(windows).__name__}")
    if windows.ndim != 4 or windows.shape[1] != channels or 0 in windows.shape:
        raise PredictorError(f"predictor {name!r}: windows must have shape (N, {channels}, S, S) with N, S > 0, got {windows.shape}")
    if not (np.issubdtype(windows.dtype, np.floating) or windows.dtype == np.bool_ or np.issubdtype(windows.dtype, np.integer)):
        raise PredictorError(f"predictor {name!r}: windows must be numeric (float32 binary channels), got dtype {windows.dtype}")
    batch = np.ascontiguousarray(windows, dtype=np.float32)
    if not np.all(np.isfinite(batch)):
        raise PredictorError(f"predictor {name!r}: windows contain NaN or infinite values")
    return batch


def _single_threaded_after_fork() -> None:
    """In a forked child: one torch thread, so OpenMP never waits for a thread pool the fork did not copy."""
    torch.set_num_threads(1)


os.register_at_fork(after_in_child=_single_threaded_after_fork)


def _set_threads(num_threads: int | None) -> None:
    """Set torch's (process-wide) intra-op thread count when explicitly asked."""
    if num_threads is None:
        return
    if not isinstance(num_threads, int) or num_threads < 1:
        raise ConfigError(f"num_threads must be a positive int or None, got {num_threads!r}")
    torch.set_num_threads(num_threads)


def check_temperature(temperature: object, where: str = "temperature") -> float:
    """``temperature`` as a float, or a :class:`ConfigError` unless it is a finite number > 0."""
    if isinstance(temperature, bool) or not isinstance(temperature, (int, float)) or not np.isfinite(temperature) or temperature <= 0:
        raise ConfigError(f"{where} must be a finite number > 0 (probabilities = sigmoid(logits / temperature)), got {temperature!r}")
    return float(temperature)


#: How a :class:`TorchPredictor` runs its network's forward pass: ``"auto"`` (ONNX Runtime when the checkpoint has a
#: matching logits graph beside it and onnxruntime is installed, else torch), ``"torch"``, ``"onnxruntime"``.
RUNTIMES = ("auto", "torch", "onnxruntime")
#: ONNX metadata key: the SHA-256 of the checkpoint file a logits graph was exported from.
ONNX_CHECKPOINT_SHA256_KEY = "senseexpo_gym.checkpoint_sha256"
#: Input name of the graphs written here.
ONNX_INPUT_NAME = "windows"
#: How to get the optional ONNX packages.
ONNX_INSTALL_HINT = "pip install 'senseexpo_gym[onnx]'"


def checkpoint_onnx_path(checkpoint: str | Path) -> Path:
    """Where a checkpoint's logits graph lives: ``name.onnx`` beside ``name.pt``."""
    return Path(checkpoint).with_suffix(".onnx")


@functools.lru_cache(maxsize=64)
def _graph_checkpoint_sha256(onnx_path: str, size: int, mtime_ns: int) -> str | None:
    """The checkpoint SHA-256 recorded in an ONNX file's metadata (None when absent or unreadable); cached per file version."""
    try:
        session = onnx_cpu_session(Path(onnx_path), 1, False)
    except PredictorError:  # a corrupt graph is no graph: the predictor runs with torch
        return None
    return session.get_modelmeta().custom_metadata_map.get(ONNX_CHECKPOINT_SHA256_KEY)


def onnx_runtime_graph(checkpoint: str | Path) -> Path | None:
    """The logits graph ``runtime="auto"`` runs for ``checkpoint``: its ``.onnx`` sibling when onnxruntime is installed and
    the graph records this checkpoint's SHA-256, else None (the predictor runs with torch)."""
    graph = checkpoint_onnx_path(checkpoint)
    if importlib.util.find_spec("onnxruntime") is None or not graph.is_file():
        return None
    stat = graph.stat()
    recorded = _graph_checkpoint_sha256(str(graph.resolve()), stat.st_size, stat.st_mtime_ns)
    if recorded is not None and recorded == content_sha256(checkpoint):
        return graph
    warnings.warn(f"ONNX graph {graph} was not exported from checkpoint {checkpoint} (its recorded SHA-256 differs, or it cannot "
                  f"be read): torch runs the checkpoint; re-export the graph with export_checkpoint_onnx", stacklevel=2)
    return None


def onnx_cpu_session(path: str | os.PathLike, num_threads: int | None = None, allow_spinning: bool | None = None) -> Any:
    """An ONNX Runtime CPU session: ``num_threads`` intra-op threads (None: torch's count, one in the evaluation's pool
    workers); idle threads spin when ``allow_spinning`` (None: unless ``OMP_WAIT_POLICY=PASSIVE``, as torch's OpenMP)."""
    import onnxruntime

    if num_threads is None:
        num_threads = torch.get_num_threads()
    elif isinstance(num_threads, bool) or not isinstance(num_threads, int) or num_threads < 1:
        raise ConfigError(f"num_threads must be a positive int or None, got {num_threads!r}")
    if allow_spinning is None:
        allow_spinning = os.environ.get("OMP_WAIT_POLICY", "").strip().upper() != "PASSIVE"
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = num_threads
    options.inter_op_num_threads = 1
    options.add_session_config_entry("session.intra_op.allow_spinning", "1" if allow_spinning else "0")
    try:
        return onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own Fail / InvalidGraph / InvalidProtobuf classes
        raise PredictorError(f"ONNX file {path} cannot be loaded by ONNX Runtime: {exc}") from exc


class _OnnxLogits:
    """An ONNX Runtime session over a logits graph: (N, C, S, S) float32 -> (N, 1, S, S) float32 logits.

    Threads and spinning as :func:`onnx_cpu_session` chooses by default: on 2 threads spinning measured 17.7 vs 29.2 ms per
    SenseExpoNet-S window, but on cores shared with other busy processes it collapses as torch's OpenMP does.
    A forked child (whose copy of the session has lost its threads) and an unpickled copy build their own session.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._open()

    def _open(self) -> None:
        self.session = onnx_cpu_session(self.path, None, None)
        (self.input,) = self.session.get_inputs()
        self.window_shape = tuple(self.input.shape[1:])
        self._pid = os.getpid()

    def __reduce__(self) -> tuple:
        return (type(self), (self.path,))

    def accepts(self, batch: np.ndarray) -> bool:
        """Whether the graph runs this batch (its channels and window side were fixed at export)."""
        return tuple(batch.shape[1:]) == self.window_shape

    def __call__(self, batch: np.ndarray) -> np.ndarray:
        if self._pid != os.getpid():
            self._open()
        (logits,) = self.session.run(None, {self.input.name: batch})
        return logits


class TorchPredictor(Predictor):
    """A :class:`Predictor` backed by a torch occupancy network (returns ``sigmoid(logits / temperature)``).

    The model is moved to ``device`` (and to channels-last memory layout, faster on CPU) in
    place and put in eval mode; ``batch_size`` windows are run per forward pass.
    ``temperature`` (> 0, default 1 = the network's own probabilities) divides the logits
    before the sigmoid: > 1 softens over-confident outputs, < 1 sharpens them.
    ``onnx_graph`` (a logits graph of this same network, see :func:`export_checkpoint_onnx`) runs the
    forward pass with ONNX Runtime instead, for windows of the exported size on the CPU; ``runtime``
    then says ``"onnxruntime"``. The graph is the network in eval mode: a caller that changes the torch
    forward (MC dropout's forced-on dropout layers) runs it inside :meth:`torch_forward`.
    """

    def __init__(
        self,
        model: OccupancyNet,
        device: str | torch.device = "cpu",
        name: str | None = None,
        batch_size: int = 16,
        channels_last: bool = True,
        num_threads: int | None = None,
        temperature: float = 1.0,
        onnx_graph: "str | Path | _OnnxLogits | None" = None,
    ) -> None:
        if not isinstance(model, OccupancyNet):
            raise PredictorError(f"TorchPredictor needs an OccupancyNet (SenseExpoNet, UNet, LamaGenerator), got {type(model).__name__}")
        if not isinstance(batch_size, int) or batch_size < 1:
            raise ConfigError(f"TorchPredictor batch_size must be a positive int, got {batch_size!r}")
        self.temperature = check_temperature(temperature)
        _set_threads(num_threads)
        self.device = torch.device(device)
        self.channels_last = bool(channels_last)
        self.batch_size = batch_size
        self.name = name or f"{model.arch_name}-{getattr(model.config, 'size', '?')}"
        self.model = model.to(self.device, memory_format=torch.channels_last if self.channels_last else torch.contiguous_format).eval()
        if onnx_graph is not None and self.device.type != "cpu":
            raise ConfigError(f"TorchPredictor {self.name!r}: an ONNX graph runs on the CPU only, not on device {self.device}")
        if onnx_graph is not None and not isinstance(onnx_graph, _OnnxLogits):
            _require_modules("TorchPredictor with an ONNX graph", "onnxruntime")
            onnx_graph = _OnnxLogits(Path(onnx_graph))
        self._onnx = onnx_graph
        self._torch_forced = False
        self._network_modules = tuple(self.model.modules())  # checked before each forward: eval() itself walks them all, 0.8 ms

    @contextlib.contextmanager
    def torch_forward(self) -> Iterator[None]:
        """Inside the block every forward pass runs the torch module (hooks, train-mode layers and all), never the graph."""
        previous, self._torch_forced = self._torch_forced, True
        try:
            yield
        finally:
            self._torch_forced = previous

    @property
    def runtime(self) -> str:
        """What runs the forward pass: ``"onnxruntime"`` (windows of the exported size) or ``"torch"``."""
        return "torch" if self._onnx is None else "onnxruntime"

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, device: str | torch.device = "cpu", name: str | None = None, expected_arch: str | None = None,
        temperature: float | None = None, runtime: str = "auto", **kwargs: Any,
    ) -> "TorchPredictor":
        """Rebuild the network saved by :func:`~senseexpo_gym.predictors.checkpoint.save_checkpoint` and wrap it.

        ``temperature=None`` takes the checkpoint's ``extra["temperature"]`` (1 when absent). ``runtime``
        (:data:`RUNTIMES`): ``"auto"`` runs the checkpoint's logits graph (:func:`onnx_runtime_graph`) with ONNX
        Runtime on the CPU when there is one, ``"torch"`` never does, ``"onnxruntime"`` must.
        """
        if runtime not in RUNTIMES:
            raise ConfigError(f"predictor runtime {runtime!r} for checkpoint {path}: must be one of {', '.join(RUNTIMES)}")
        model, meta = load_checkpoint(path, expected_arch=expected_arch)
        if not isinstance(model, OccupancyNet):
            raise PredictorError(f"checkpoint {path} holds a {model.arch_name!r} network, which is not a map predictor")
        if temperature is None:
            temperature = checkpoint_temperature(meta, path)
        graph = None
        if runtime != "torch" and torch.device(device).type == "cpu":
            graph = onnx_runtime_graph(path)
        if runtime == "onnxruntime" and graph is None:
            installed = "installed" if importlib.util.find_spec("onnxruntime") is not None else f"not installed: {ONNX_INSTALL_HINT}"
            raise PredictorError(f"runtime 'onnxruntime' for checkpoint {path}: needs the CPU, the onnxruntime package ({installed}) and "
                                 f"a logits graph {checkpoint_onnx_path(path)} exported from this checkpoint (export_checkpoint_onnx)")
        return cls(model, device=device, name=name or Path(path).stem, temperature=temperature, onnx_graph=graph, **kwargs)

    def with_temperature(self, temperature: float, name: str | None = None) -> "TorchPredictor":
        """Another predictor over the SAME network (weights shared, not copied) with another temperature."""
        return type(self)(self.model, device=self.device, name=name or self.name, batch_size=self.batch_size,
                          channels_last=self.channels_last, temperature=temperature, onnx_graph=self._onnx)

    def predict_logits(self, windows: np.ndarray) -> np.ndarray:
        """(N, 3, S, S) float32 binary windows -> (N, S, S) float32 raw network logits (no temperature)."""
        return self._run(windows, probabilities=False)

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """(N, 3, S, S) float32 binary windows -> (N, S, S) float32 occupancy probabilities ``sigmoid(logits / temperature)``."""
        return self._run(windows, probabilities=True)

    def predict_samples(self, windows: np.ndarray, samples: int) -> np.ndarray:
        """``samples`` torch forward passes of the windows -> (samples, N, S, S) float32 probabilities, each checked as
        :meth:`__call__` checks one, and the same as ``samples`` calls would give (torch's random draws in the same order).

        The passes differ only where dropout layers sample (MC dropout forces them on), so the network's
        :meth:`~OccupancyNet.deterministic_features` is computed once, not once per pass: for SenseExpoNet-S it is
        a third of the forward time. Always the torch module, never the ONNX graph (which has no dropout).
        """
        batch = as_window_batch(windows, self.model.in_channels, self.name)
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            raise ConfigError(f"predict_samples needs a positive int number of samples, got {samples!r}")
        if type(self).predict is not TorchPredictor.predict:  # a subclass with its own predict: its own passes
            return np.stack([self(batch) for _ in range(samples)])
        self._eval()
        with torch.inference_mode():
            features = [self.model.deterministic_features(self._tensor(chunk)) for chunk in self._chunks(batch)]
            passes = [self._output([self._head(self.model.logits_from_features(f), True) for f in features])
                      for _ in range(samples)]
        return np.stack([check_prediction(p, batch, self.name) for p in passes])

    def _run(self, windows: np.ndarray, probabilities: bool) -> np.ndarray:
        batch = as_window_batch(windows, self.model.in_channels, self.name)
        self._eval()
        outputs = []
        with torch.inference_mode():
            for chunk in self._chunks(batch):
                if self._onnx is not None and not self._torch_forced and self._onnx.accepts(chunk):
                    logits = torch.from_numpy(self._onnx(chunk))
                else:
                    logits = self.model(self._tensor(chunk))
                outputs.append(self._head(logits, probabilities))
        return self._output(outputs)

    def _eval(self) -> None:
        if any(module.training for module in self._network_modules):
            self.model.eval()

    def _chunks(self, batch: np.ndarray) -> Iterator[np.ndarray]:
        """The batch in forward-pass chunks of ``batch_size`` windows."""
        for start in range(0, batch.shape[0], self.batch_size):
            yield batch[start : start + self.batch_size]

    def _tensor(self, chunk: np.ndarray) -> torch.Tensor:
        x = torch.from_numpy(chunk).to(self.device)
        return x.contiguous(memory_format=torch.channels_last) if self.channels_last else x

    def _head(self, logits: torch.Tensor, probabilities: bool) -> torch.Tensor:
        """(n, 1, S, S) logits -> (n, S, S) float32 logits or ``sigmoid(logits / temperature)``."""
        logits = logits[:, 0].float()
        if probabilities:
            logits = torch.sigmoid(logits if self.temperature == 1.0 else logits / self.temperature)
        return logits

    @staticmethod
    def _output(outputs: list[torch.Tensor]) -> np.ndarray:
        return np.ascontiguousarray(np.concatenate([o.cpu().numpy() for o in outputs], axis=0), dtype=np.float32)


class _ProbabilityGraph(nn.Module):
    """Wraps a network so that its exported graph outputs probabilities ``sigmoid(logits / temperature)``, not logits."""

    def __init__(self, model: OccupancyNet, temperature: float = 1.0) -> None:
        super().__init__()
        self.model = model
        self.temperature = check_temperature(temperature)

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        logits = self.model(windows)
        if self.temperature != 1.0:  # a constant Div node in the exported graph
            logits = logits / self.temperature
        return torch.sigmoid(logits)


def _require_modules(purpose: str, *modules: str) -> None:
    """Raise ``ModuleNotFoundError`` naming the pip packages an optional feature needs."""
    absent = [module for module in modules if importlib.util.find_spec(module) is None]
    if absent:
        raise ModuleNotFoundError(f"{purpose} needs the optional package(s) {absent}: pip install {' '.join(absent)}", name=absent[0])


def export_onnx(model: "OccupancyNet | TorchPredictor", path: str | Path, window_cells: int = 256, temperature: float | None = None,
                output: str = "probabilities", metadata: dict[str, str] | None = None) -> Path:
    """Export ``model``'s probability graph: input "windows" (N, 3, S, S) -> output "occupancy" (N, 1, S, S).

    ``output="logits"`` exports the network's forward pass instead (output "logits", no temperature):
    the graph a :class:`TorchPredictor` runs with ``onnx_graph``. ``metadata`` goes into the file's
    metadata properties. The file is written atomically.

    Uses torch's dynamo ONNX exporter (``rfft2``/``irfft2`` become ONNX DFT ops, opset 18).
    The window side S is fixed to ``window_cells``; the batch size N is dynamic.
    ``model`` is a network or a :class:`TorchPredictor`; the graph outputs
    ``sigmoid(logits / temperature)`` with ``temperature`` defaulting to the predictor's (1 for a
    bare network), so a calibrated predictor exports calibrated.
    Needs the optional packages ``onnx`` and ``onnxscript``.
    """
    _require_modules("ONNX export", "onnx", "onnxscript")
    if output not in ("probabilities", "logits"):
        raise ConfigError(f"export_onnx output {output!r}: must be 'probabilities' or 'logits'")
    if isinstance(model, TorchPredictor):
        temperature = model.temperature if temperature is None else temperature
        model = model.model
    temperature = 1.0 if temperature is None else check_temperature(temperature)
    if not isinstance(model, OccupancyNet):
        raise PredictorError(f"export_onnx needs an OccupancyNet, got {type(model).__name__}")
    path = Path(path)
    if not path.parent.is_dir():
        raise MapNotFoundError(f"cannot write ONNX file {path}: folder {path.parent} does not exist")
    example = torch.zeros(2, model.in_channels, window_cells, window_cells)
    model.check_input(example)
    graph = _ProbabilityGraph(model, temperature).eval() if output == "probabilities" else model.eval()
    batch = torch.export.Dim("batch", min=1, max=4096)
    exporter_log = logging.getLogger("torch.onnx")
    previous_level = exporter_log.level
    exporter_log.setLevel(logging.ERROR)  # it warns about absent torchvision ops we do not use
    try:
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings(), tempfile.TemporaryDirectory() as scratch:
            warnings.simplefilter("ignore")  # it also prints progress lines
            scratch_path = Path(scratch) / "graph.onnx"
            torch.onnx.export(
                graph,
                (example,),
                str(scratch_path),
                input_names=[ONNX_INPUT_NAME],
                output_names=["occupancy" if output == "probabilities" else "logits"],
                dynamo=True,
                opset_version=18,
                dynamic_shapes=({0: batch},),  # by position: the networks name their argument x
                external_data=False,
            )
            import onnx

            proto = onnx.load(str(scratch_path))
            if metadata:
                existing = {prop.key: prop.value for prop in proto.metadata_props}
                onnx.helper.set_model_props(proto, {**existing, **{key: str(value) for key, value in metadata.items()}})
            atomic_write_bytes(path, proto.SerializeToString())
    finally:
        exporter_log.setLevel(previous_level)
    return path


def export_checkpoint_onnx(checkpoint: str | Path, window_cells: int = 256) -> Path:
    """Write ``checkpoint``'s logits graph beside it (:func:`checkpoint_onnx_path`), recording the checkpoint's SHA-256,
    so that :meth:`TorchPredictor.from_checkpoint` runs it with ONNX Runtime; returns the graph's path.

    Export it only where ONNX Runtime is the faster runtime for that network (``benchmarks/bench_predictor_latency.py``).
    """
    checkpoint = Path(checkpoint)
    model, _ = load_checkpoint(checkpoint)
    if not isinstance(model, OccupancyNet):
        raise PredictorError(f"checkpoint {checkpoint} holds a {model.arch_name!r} network, which is not a map predictor")
    return export_onnx(model, checkpoint_onnx_path(checkpoint), window_cells, output="logits",
                       metadata={ONNX_CHECKPOINT_SHA256_KEY: content_sha256(checkpoint)})


class OnnxRuntimePredictor(Predictor):
    """A :class:`Predictor` running an ONNX file from :func:`export_onnx` with ONNX Runtime on CPU.

    ``num_threads`` intra-op threads (None: torch's count); idle threads spin when ``allow_spinning``
    (None: unless ``OMP_WAIT_POLICY=PASSIVE``; sleeping is better when other processes share the cores).
    """

    def __init__(self, path: str | Path, name: str | None = None, num_threads: int | None = None, allow_spinning: bool | None = None) -> None:
        _require_modules("OnnxRuntimePredictor", "onnxruntime")
        path = Path(path)
        if not path.is_file():
            raise MapNotFoundError(f"ONNX file {path} does not exist")
        self.session = onnx_cpu_session(path, num_threads, allow_spinning)
        inputs = self.session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            raise PredictorError(f"ONNX file {path} is not a window predictor: expected one (N, C, S, S) input, got {[(i.name, i.shape) for i in inputs]}")
        self.input = inputs[0]
        self.name = name or path.stem
        self.input_shape = tuple(self.input.shape)

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """(N, 3, S, S) float32 windows -> (N, S, S) float32 probabilities (S must be the exported window side)."""
        batch = as_window_batch(windows, int(self.input_shape[1]), self.name)
        if batch.shape[2:] != tuple(self.input_shape[2:]):
            raise PredictorError(f"predictor {self.name!r}: exported for {self.input_shape[2]}x{self.input_shape[3]} windows, got {batch.shape[2]}x{batch.shape[3]}")
        (occupancy,) = self.session.run(None, {self.input.name: batch})
        return np.ascontiguousarray(occupancy[:, 0], dtype=np.float32)
