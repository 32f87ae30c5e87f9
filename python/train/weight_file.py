"""Reader and writer of pinnpid ``.pinn`` weight files, and a numpy reference evaluation.

The format (version 1) is specified in ``models/FORMAT.md``; the C++ side is
``cpp/include/pinnpid/weight_file.hpp``. For the same values both writers produce the same
bytes. Only numpy is needed: training code converts its tensors to arrays first.

Model semantics (``forward``)::

    s = (z - input_offset) * input_scale
    h = tanh(W_l h + b_l) for the hidden layers (h_0 = s), n = W_L h + b_L
    y_plain = n * output_scale + output_offset
    y = y_plain                       (output_form "plain")
    y = z[1:1+Out] + z[0] * y_plain   (output_form "initial_state_residual")
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence, Union

import numpy as np

MAGIC = "PINNPID-MLP"
VERSION = 1
PLAIN = "plain"
INITIAL_STATE_RESIDUAL = "initial_state_residual"
OUTPUT_FORMS = (PLAIN, INITIAL_STATE_RESIDUAL)
TRAINED_SCALARS = ("float32", "float64")
CHECKSUM_PREFIX = "checksum fnv1a64 "

_FNV_OFFSET = 0xCBF29CE484222325
_FNV_PRIME = 0x100000001B3
_MASK64 = 0xFFFFFFFFFFFFFFFF
# What C++'s std::from_chars accepts for the numbers writers produce (no leading '+').
_NUMBER = re.compile(r"-?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|-?(?:inf|infinity|nan)", re.IGNORECASE)
_INTEGER = re.compile(r"-?\d+")
_BLANKS = re.compile(r"[ \t]+")

PathLike = Union[str, "os.PathLike[str]"]


class WeightFileError(ValueError):
    """A rejected weight file; ``code`` is the C++ code without its ``k`` (``"bad_magic"``)."""

    def __init__(self, code: str, detail: str) -> None:
        super().__init__(f"{code.replace('_', ' ')}: {detail}")
        self.code = code
        self.detail = detail


@dataclass
class TestSample:
    """One reference evaluation: ``output = y(input)``, ``jacobian = dy/dz`` (Out x In)."""

    input: np.ndarray
    output: np.ndarray
    jacobian: np.ndarray


@dataclass
class MlpWeights:
    """Everything a ``.pinn`` file holds. ``weights[l]`` has shape (size_{l+1}, size_l)."""

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    input_offset: np.ndarray
    input_scale: np.ndarray
    output_offset: np.ndarray
    output_scale: np.ndarray
    output_form: str = PLAIN
    plant: str = "unknown"
    dt: float = 0.0
    t_max: float = 0.0
    state_lower: np.ndarray = field(default_factory=lambda: np.zeros(0))
    state_upper: np.ndarray = field(default_factory=lambda: np.zeros(0))
    input_lower: np.ndarray = field(default_factory=lambda: np.zeros(0))
    input_upper: np.ndarray = field(default_factory=lambda: np.zeros(0))
    trained_scalar: str = "float64"
    description: str = ""
    activation: str = "tanh"
    test_vector: list[TestSample] = field(default_factory=list)

    @property
    def layer_sizes(self) -> list[int]:
        return [int(self.weights[0].shape[1])] + [int(w.shape[0]) for w in self.weights]

    @property
    def input_size(self) -> int:
        return self.layer_sizes[0]

    @property
    def output_size(self) -> int:
        return self.layer_sizes[-1]

    def with_test_vector(self, inputs: np.ndarray) -> "MlpWeights":
        """A copy whose test vector evaluates this model (numpy, float64) at ``inputs`` rows."""
        z = np.atleast_2d(np.asarray(inputs, dtype=np.float64))
        y = forward(self, z)
        jac = jacobian(self, z)
        samples = [TestSample(z[k].copy(), y[k].copy(), jac[k].copy()) for k in range(z.shape[0])]
        return MlpWeights(**{**self.__dict__, "test_vector": samples})


def fnv1a64(data: bytes) -> int:
    """FNV-1a, 64 bit."""
    h = _FNV_OFFSET
    for byte in data:
        h = ((h ^ byte) * _FNV_PRIME) & _MASK64
    return h


def checksum_line(content: bytes) -> str:
    return f"{CHECKSUM_PREFIX}{fnv1a64(content):016x}\n"


# ---- numpy reference evaluation -----------------------------------------------------------

def _hidden(weights: MlpWeights, z: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Activations of every hidden layer for a batch z (n, In), and the plain output."""
    h = (z - weights.input_offset) * weights.input_scale
    activations = []
    for w, b in zip(weights.weights[:-1], weights.biases[:-1]):
        h = np.tanh(h @ w.T + b)
        activations.append(h)
    plain = (h @ weights.weights[-1].T + weights.biases[-1]) * weights.output_scale + weights.output_offset
    return activations, plain


def _batch(z: np.ndarray) -> tuple[np.ndarray, bool]:
    array = np.asarray(z, dtype=np.float64)
    return np.atleast_2d(array), array.ndim == 1


def forward(weights: MlpWeights, z: np.ndarray) -> np.ndarray:
    """y(z) for one sample (In,) or a batch (n, In)."""
    batch, single = _batch(z)
    _, plain = _hidden(weights, batch)
    y = plain
    if weights.output_form == INITIAL_STATE_RESIDUAL:
        out = weights.output_size
        y = batch[:, 1:1 + out] + batch[:, :1] * plain
    return y[0] if single else y


def jacobian(weights: MlpWeights, z: np.ndarray) -> np.ndarray:
    """dy/dz, shape (Out, In) for one sample or (n, Out, In) for a batch (forward mode)."""
    batch, single = _batch(z)
    activations, plain = _hidden(weights, batch)
    # tangent[k] = d h / d z of sample k
    tangent = np.broadcast_to(weights.weights[0] * weights.input_scale, (batch.shape[0],) + weights.weights[0].shape)
    tangent = (1.0 - activations[0] ** 2)[:, :, None] * tangent
    for w, h in zip(weights.weights[1:-1], activations[1:]):
        tangent = (1.0 - h ** 2)[:, :, None] * np.einsum("ij,kjl->kil", w, tangent)
    jac = weights.output_scale[None, :, None] * np.einsum("ij,kjl->kil", weights.weights[-1], tangent)
    if weights.output_form == INITIAL_STATE_RESIDUAL:
        out = weights.output_size
        jac = batch[:, :1, None] * jac
        jac[:, :, 0] += plain
        jac[:, :, 1:1 + out] += np.eye(out)
    return jac[0] if single else jac


# ---- validation -----------------------------------------------------------------------------

def validate(weights: MlpWeights) -> None:
    """Raises WeightFileError unless the weights form a consistent, finite tanh MLP."""
    def fail(detail: str, code: str = "malformed") -> None:
        raise WeightFileError(code, detail)

    if weights.activation != "tanh":
        fail(f"activation {weights.activation!r} is not supported (only 'tanh')", "unsupported_activation")
    if len(weights.weights) < 2 or len(weights.weights) != len(weights.biases):
        fail("need at least one hidden layer and one bias per weight matrix")
    sizes = weights.layer_sizes
    for l, (w, b) in enumerate(zip(weights.weights, weights.biases)):
        if w.ndim != 2 or w.shape[1] != sizes[l] or b.shape != (w.shape[0],):
            fail(f"layer {l}: weight {w.shape} and bias {b.shape} do not chain from size {sizes[l]}")
        for name, values in (("weight", w), ("bias", b)):
            if not np.all(np.isfinite(values)):
                fail(f"layer {l} {name} has non-finite entries", "non_finite_weight")
    inputs, outputs = sizes[0], sizes[-1]
    for name, size in (("input_offset", inputs), ("input_scale", inputs),
                       ("output_offset", outputs), ("output_scale", outputs)):
        values = getattr(weights, name)
        if values.shape != (size,):
            fail(f"{name} has shape {values.shape}, expected ({size},)")
        if not np.all(np.isfinite(values)):
            fail(f"{name} has non-finite entries", "non_finite_weight")
    if weights.output_form not in OUTPUT_FORMS:
        fail(f"output_form {weights.output_form!r} is not one of {OUTPUT_FORMS}")
    if weights.output_form == INITIAL_STATE_RESIDUAL and inputs < 1 + outputs:
        fail(f"initial_state_residual needs input size >= {1 + outputs}, got {inputs}")
    if not weights.plant or any(c.isspace() for c in weights.plant):
        fail(f"plant name {weights.plant!r} must be one non-empty word")
    if weights.trained_scalar not in TRAINED_SCALARS:
        fail(f"trained_scalar {weights.trained_scalar!r} must be one of {TRAINED_SCALARS}")
    if "\n" in weights.description or "\r" in weights.description:
        fail("description must be a single line")
    if not (math.isfinite(weights.dt) and math.isfinite(weights.t_max) and 0.0 <= weights.dt <= weights.t_max):
        fail(f"need finite 0 <= dt <= t_max, got dt {weights.dt}, t_max {weights.t_max}")
    for box in ("state", "input"):
        lower, upper = getattr(weights, f"{box}_lower"), getattr(weights, f"{box}_upper")
        if lower.shape != upper.shape or lower.ndim != 1:
            fail(f"{box} box bounds have shapes {lower.shape} and {upper.shape}")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower <= upper)):
            fail(f"{box} box must be finite with lower <= upper")
    boxed = weights.state_lower.size + weights.input_lower.size
    if boxed and boxed + 1 != inputs:
        fail(f"state box ({weights.state_lower.size}) and input box ({weights.input_lower.size}) "
             f"plus time must cover the {inputs} inputs")
    if not weights.test_vector:
        fail("the test vector must hold at least one sample")
    for k, sample in enumerate(weights.test_vector):
        shapes = (sample.input.shape, sample.output.shape, sample.jacobian.shape)
        if shapes != ((inputs,), (outputs,), (outputs, inputs)):
            fail(f"test sample {k} has shapes {shapes}")
        if not all(np.all(np.isfinite(a)) for a in (sample.input, sample.output, sample.jacobian)):
            fail(f"test sample {k} has non-finite entries")


# ---- writing --------------------------------------------------------------------------------

def _number(value: float) -> str:
    return format(float(value), ".17g")


def _vector_line(key: str, values: np.ndarray) -> str:
    flat = np.asarray(values, dtype=np.float64).ravel()
    return " ".join([key, str(flat.size)] + [_number(v) for v in flat]) + "\n"


def _matrix_lines(key: str, values: np.ndarray) -> str:
    matrix = np.asarray(values, dtype=np.float64)
    rows = [" ".join(_number(v) for v in row) + "\n" for row in matrix]
    return f"{key} {matrix.shape[0]} {matrix.shape[1]}\n" + "".join(rows)


def serialize(weights: MlpWeights) -> bytes:
    """The bytes of the weight file for ``weights`` (validated first)."""
    validate(weights)
    parts = [
        f"{MAGIC}\nversion {VERSION}\n",
        f"plant {weights.plant}\n",
        f"description {weights.description}\n" if weights.description else "description\n",
        f"trained_scalar {weights.trained_scalar}\n",
        f"activation {weights.activation}\n",
        f"output_form {weights.output_form}\n",
        f"dt {_number(weights.dt)}\n",
        f"t_max {_number(weights.t_max)}\n",
        " ".join(["layer_sizes", str(len(weights.layer_sizes))] + [str(s) for s in weights.layer_sizes]) + "\n",
        _vector_line("input_offset", weights.input_offset),
        _vector_line("input_scale", weights.input_scale),
        _vector_line("output_offset", weights.output_offset),
        _vector_line("output_scale", weights.output_scale),
        _vector_line("state_lower", weights.state_lower),
        _vector_line("state_upper", weights.state_upper),
        _vector_line("input_lower", weights.input_lower),
        _vector_line("input_upper", weights.input_upper),
    ]
    for l, (w, b) in enumerate(zip(weights.weights, weights.biases)):
        parts.append(_matrix_lines(f"layer {l} weight", w))
        parts.append(_vector_line(f"layer {l} bias", b))
    parts.append(f"test_samples {len(weights.test_vector)}\n")
    for k, sample in enumerate(weights.test_vector):
        parts.append(_vector_line(f"sample {k} input", sample.input))
        parts.append(_vector_line(f"sample {k} output", sample.output))
        parts.append(_matrix_lines(f"sample {k} jacobian", sample.jacobian))
    content = "".join(parts).encode("utf-8")
    return content + checksum_line(content).encode("ascii")


def write_weight_file(path: PathLike, weights: MlpWeights) -> None:
    """Writes PATH.tmp, then renames it over PATH (readers never see half a file)."""
    data = serialize(weights)
    temporary = Path(f"{os.fspath(path)}.tmp")
    try:
        temporary.write_bytes(data)
        os.replace(temporary, path)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise WeightFileError("cannot_write", f"cannot write '{os.fspath(path)}': {error}") from error


# ---- reading --------------------------------------------------------------------------------

def _tokens(line: str) -> list[str]:
    """Fields of a line, split at spaces and tabs only (as the C++ reader does)."""
    return [token for token in _BLANKS.split(line) if token]


class _Lines:
    """The body lines with their numbers, for precise messages."""

    def __init__(self, lines: Sequence[str], first_number: int) -> None:
        self._lines = lines
        self._index = 0
        self._first = first_number
        self.line_number = first_number - 1

    def fail(self, detail: str, code: str = "malformed") -> None:
        raise WeightFileError(code, f"line {self.line_number}: {detail}")

    def next(self, expected: str) -> str:
        if self._index >= len(self._lines):
            self.line_number = self._first + self._index
            self.fail(f"expected {expected}, but the content ends here (before the checksum line)")
        line = self._lines[self._index]
        self._index += 1
        self.line_number = self._first + self._index - 1
        return line

    def at_end(self) -> bool:
        return self._index >= len(self._lines)

    def keyed(self, key: str) -> list[str]:
        """The tokens after ``key`` on the next line."""
        line = self.next(f"'{key}'")
        tokens = _tokens(line)
        words = key.split(" ")
        if tokens[:len(words)] != words:
            self.fail(f"expected '{key}', got {line[:60]!r}")
        return tokens[len(words):]

    def integer(self, token: str, name: str, low: int, high: int) -> int:
        if not _INTEGER.fullmatch(token):
            self.fail(f"{name}: {token!r} is not an integer")
        value = int(token)
        if not low <= value <= high:
            self.fail(f"{name}: {value} is outside [{low}, {high}]")
        return value

    def number(self, token: str, name: str, parameter: bool) -> float:
        if not _NUMBER.fullmatch(token):
            self.fail(f"{name}: {token!r} is not a number")
        value = float(token)
        if not math.isfinite(value):
            self.fail(f"{name} is {token!r} (not finite)", "non_finite_weight" if parameter else "malformed")
        return value

    def vector(self, key: str, expected: int | None, parameter: bool) -> np.ndarray:
        tokens = self.keyed(key)
        if not tokens:
            self.fail(f"'{key}' needs a count")
        count = self.integer(tokens[0], f"{key} count", 0, 1 << 20)
        if expected is not None and count != expected:
            self.fail(f"{key}: expected {expected} values, the line declares {count}")
        if len(tokens) - 1 != count:
            self.fail(f"{key}: expected {count} numbers, got {len(tokens) - 1}")
        return np.array([self.number(t, f"{key}[{i}]", parameter) for i, t in enumerate(tokens[1:])],
                        dtype=np.float64)

    def matrix(self, key: str, rows: int, cols: int, parameter: bool) -> np.ndarray:
        tokens = self.keyed(key)
        if len(tokens) != 2:
            self.fail(f"'{key}' needs exactly a row and a column count")
        shape = (self.integer(tokens[0], f"{key} rows", 0, 1 << 20), self.integer(tokens[1], f"{key} columns", 0, 1 << 20))
        if shape != (rows, cols):
            self.fail(f"{key}: expected a {rows} x {cols} matrix, the line declares {shape[0]} x {shape[1]}")
        values = np.empty((rows, cols))
        for i in range(rows):
            row = _tokens(self.next(f"{key} row {i}"))
            if len(row) != cols:
                self.fail(f"{key} row {i}: expected {cols} numbers, got {len(row)}")
            values[i] = [self.number(t, f"{key}[{i}][{j}]", parameter) for j, t in enumerate(row)]
        return values

    def word(self, key: str) -> str:
        tokens = self.keyed(key)
        if len(tokens) != 1:
            self.fail(f"'{key}' needs exactly one value")
        return tokens[0]


def _text(data: bytes) -> str:
    return data.decode("utf-8", "replace")


def _check_envelope(data: bytes) -> tuple[list[str], int]:
    """Magic, version, checksum; returns the body lines and the number of the first."""
    if not data:
        raise WeightFileError("truncated", "the file is empty")
    first_end = data.find(b"\n")
    magic = data[:first_end] if first_end >= 0 else data
    if magic != MAGIC.encode():
        if first_end < 0 and MAGIC.encode().startswith(magic):
            raise WeightFileError("truncated", f"the file ends inside its first line {_text(magic)!r}")
        raise WeightFileError("bad_magic", f"line 1: expected the magic '{MAGIC}' of a pinnpid weight file, "
                                           f"got {_text(magic[:60])!r}")
    version_end = data.find(b"\n", first_end + 1)
    if version_end < 0:
        raise WeightFileError("truncated", "the file ends inside its version line (line 2)")
    version_line = data[first_end + 1:version_end].decode("utf-8", "replace")
    match = re.fullmatch(r"version (-?\d+)", version_line)
    if not match:
        raise WeightFileError("malformed", f"line 2: expected 'version <integer>', got {version_line[:60]!r}")
    if int(match.group(1)) != VERSION:
        raise WeightFileError("unsupported_version", f"format version {match.group(1)} is not supported "
                                                     f"(this reader knows version {VERSION})")
    body_end = data.rfind(b"\n", 0, len(data) - 1) + 1
    last_line = data[body_end:]
    if not data.endswith(b"\n") or not last_line.startswith(b"checksum ") or body_end <= version_end:
        raise WeightFileError("truncated", f"the file does not end with its checksum line (last line is "
                                           f"{_text(last_line[:60])!r}): it was cut short or has trailing content")
    match = re.fullmatch(rb"checksum fnv1a64 ([0-9a-fA-F]{16})\n", last_line)
    if not match:
        raise WeightFileError("malformed", f"expected 'checksum fnv1a64 <16 hex digits>', got {_text(last_line[:60])!r}")
    stored, computed = int(match.group(1), 16), fnv1a64(data[:body_end])
    if stored != computed:
        raise WeightFileError("checksum_mismatch", f"the file says {stored:016x}, its content hashes to "
                                                   f"{computed:016x}: the file was modified or corrupted")
    body = data[version_end + 1:body_end].decode("utf-8")
    return body.split("\n")[:-1], 3


def parse(data: bytes) -> MlpWeights:
    """Parses the bytes of a weight file, with the C++ reader's checks and messages."""
    body, first = _check_envelope(data)
    lines = _Lines(body, first)
    plant_tokens = lines.keyed("plant")
    if len(plant_tokens) != 1:
        lines.fail("'plant' needs exactly one word")
    plant = plant_tokens[0]
    description_line = lines.next("'description'")
    if description_line != "description" and not description_line.startswith("description "):
        lines.fail(f"expected 'description', got {description_line[:60]!r}")
    description = description_line[len("description "):]
    trained_scalar = lines.word("trained_scalar")
    if trained_scalar not in TRAINED_SCALARS:
        lines.fail(f"trained_scalar must be 'float32' or 'float64', got {trained_scalar!r}")
    activation = lines.word("activation")
    if activation != "tanh":
        lines.fail(f"activation {activation!r} is not supported (only 'tanh')", "unsupported_activation")
    output_form = lines.word("output_form")
    if output_form not in OUTPUT_FORMS:
        lines.fail(f"output_form must be 'plain' or 'initial_state_residual', got {output_form!r}")
    dt = lines.number(lines.word("dt"), "dt", False)
    t_max = lines.number(lines.word("t_max"), "t_max", False)
    size_tokens = lines.keyed("layer_sizes")
    if not size_tokens:
        lines.fail("'layer_sizes' needs a count")
    count = lines.integer(size_tokens[0], "layer_sizes count", 3, 1024)
    if len(size_tokens) - 1 != count:
        lines.fail(f"layer_sizes: expected {count} sizes, got {len(size_tokens) - 1}")
    sizes = [lines.integer(t, f"layer size {i}", 1, 1 << 20) for i, t in enumerate(size_tokens[1:])]
    inputs, outputs = sizes[0], sizes[-1]
    scaling = {name: lines.vector(name, size, True) for name, size in (
        ("input_offset", inputs), ("input_scale", inputs), ("output_offset", outputs), ("output_scale", outputs))}
    state_lower = lines.vector("state_lower", None, False)
    state_upper = lines.vector("state_upper", state_lower.size, False)
    input_lower = lines.vector("input_lower", None, False)
    input_upper = lines.vector("input_upper", input_lower.size, False)
    weights, biases = [], []
    for l in range(len(sizes) - 1):
        weights.append(lines.matrix(f"layer {l} weight", sizes[l + 1], sizes[l], True))
        biases.append(lines.vector(f"layer {l} bias", sizes[l + 1], True))
    samples = lines.integer(lines.word("test_samples"), "test_samples", 1, 1 << 20)
    test_vector = []
    for k in range(samples):
        test_vector.append(TestSample(
            input=lines.vector(f"sample {k} input", inputs, False),
            output=lines.vector(f"sample {k} output", outputs, False),
            jacobian=lines.matrix(f"sample {k} jacobian", outputs, inputs, False)))
    if not lines.at_end():
        line = lines.next("the checksum line")
        lines.fail(f"unexpected line {line[:60]!r} after the test vector")
    result = MlpWeights(weights=weights, biases=biases, output_form=output_form, plant=plant, dt=dt, t_max=t_max,
                        state_lower=state_lower, state_upper=state_upper, input_lower=input_lower,
                        input_upper=input_upper, trained_scalar=trained_scalar, description=description,
                        activation=activation, test_vector=test_vector, **scaling)
    validate(result)
    return result


def read_weight_file(path: PathLike) -> MlpWeights:
    try:
        data = Path(path).read_bytes()
    except OSError as error:
        raise WeightFileError("cannot_open", f"cannot open weight file '{os.fspath(path)}': {error}") from error
    try:
        return parse(data)
    except WeightFileError as error:
        raise WeightFileError(error.code, f"{os.fspath(path)}: {error.detail}") from None


def max_test_vector_error(weights: MlpWeights) -> float:
    """Largest |got - expected| / max(1, |expected|) of the numpy reference over the test vector."""
    worst = 0.0
    for sample in weights.test_vector:
        for got, expected in ((forward(weights, sample.input), sample.output),
                              (jacobian(weights, sample.input), sample.jacobian)):
            worst = max(worst, float(np.max(np.abs(got - expected) / np.maximum(1.0, np.abs(expected)))))
    return worst

