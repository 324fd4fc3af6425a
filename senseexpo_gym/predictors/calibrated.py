"""The calibrated shipped predictors: the fitted sigmoid temperatures and the loader the registry uses.

Temperature scaling (Guo et al. 2017, for a sigmoid output): the networks' ``forward`` returns
logits ``z`` and :class:`~senseexpo_gym.predictors.torch_predictor.TorchPredictor` returns
``sigmoid(z / T)``. The shipped temperatures live in one record beside the weights,
``weights/temperatures.json`` (:data:`TEMPERATURES_FILE`): for each shipped checkpoint it holds
the temperature, the content SHA-256 of the checkpoint it was fitted on, the validation data
(``kth-val-1024``, the seed-3 KTH *training-floor* set: never a test floor) and the command.
``senseexpo-calibrate --update-shipped --data VAL_DIR`` re-fits them all and rewrites the
record (:func:`senseexpo_gym.research.calibration.update_shipped_temperatures`).

The names ``"senseexpo-s-calibrated"``, ``"unet-s-calibrated"``, ``"lama-s-calibrated"`` load the
shipped checkpoints with them (:func:`load_calibrated`), which refuses a checkpoint whose content
is not the one its temperature was fitted on (a retrained checkpoint with a stale temperature).
"""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path
from typing import Any

from senseexpo_gym.errors import PredictorError
from senseexpo_gym.predictors.base import Predictor

#: The record of the shipped temperatures, in the weights folder beside the checkpoints.
TEMPERATURES_FILE = "temperatures.json"
#: Its ``format`` field and version.
TEMPERATURES_FORMAT = "senseexpo_gym.shipped_temperatures"
TEMPERATURES_FORMAT_VERSION = 1
#: Keys every checkpoint's entry holds.
ENTRY_KEYS = ("temperature", "fitted_temperature", "checkpoint", "checkpoint_sha256", "data", "command")
#: Registered name of a calibrated shipped model -> the shipped model it calibrates.
CALIBRATED_SUFFIX = "-calibrated"
#: The command that re-fits the record (printed in the error for a stale temperature).
UPDATE_COMMAND = "senseexpo-calibrate --update-shipped --data VAL_DIR"


def temperatures_record_path() -> Path:
    """Filesystem path of the shipped temperatures record (``weights/temperatures.json`` in the installed package)."""
    from senseexpo_gym.predictors.pretrained import WEIGHTS_FOLDER, WEIGHTS_PACKAGE

    return Path(str(resources.files(WEIGHTS_PACKAGE).joinpath(WEIGHTS_FOLDER, TEMPERATURES_FILE)))


def check_temperature_record(record: object, source: str) -> dict[str, Any]:
    """The record as a dict, checked: format, version, and per checkpoint a positive finite temperature and every key of :data:`ENTRY_KEYS`."""
    if not isinstance(record, dict) or record.get("format") != TEMPERATURES_FORMAT:
        found = record.get("format") if isinstance(record, dict) else type(record).__name__
        raise PredictorError(f"{source}: not a {TEMPERATURES_FORMAT!r} record (its 'format' is {found!r})")
    if record.get("format_version") != TEMPERATURES_FORMAT_VERSION:
        raise PredictorError(f"{source}: format version {record.get('format_version')!r}; this library reads {TEMPERATURES_FORMAT_VERSION}")
    entries = record.get("temperatures")
    if not isinstance(entries, dict) or not entries:
        raise PredictorError(f"{source}: 'temperatures' must map each shipped checkpoint name to its entry")
    for name, entry in entries.items():
        missing = [key for key in ENTRY_KEYS if not isinstance(entry, dict) or key not in entry]
        if missing:
            raise PredictorError(f"{source}: the entry of {name!r} lacks {', '.join(missing)}")
        temperature = entry["temperature"]
        if isinstance(temperature, bool) or not isinstance(temperature, (int, float)) or not math.isfinite(temperature) or temperature <= 0:
            raise PredictorError(f"{source}: the temperature of {name!r} must be a positive finite number, got {temperature!r}")
    return record


def read_temperature_record(path: str | Path | None = None) -> dict[str, Any]:
    """The shipped temperatures record (or the one at ``path``), checked by :func:`check_temperature_record`."""
    path = temperatures_record_path() if path is None else Path(path)
    try:
        record = json.loads(path.read_text())
    except OSError as exc:
        raise PredictorError(f"temperature record {path} cannot be read ({exc.strerror or exc})") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PredictorError(f"temperature record {path} is not valid JSON ({exc})") from exc
    return check_temperature_record(record, str(path))


#: Shipped checkpoint name -> its temperature, as the record held it when this module was imported.
SHIPPED_TEMPERATURES: dict[str, float] = {name: float(entry["temperature"]) for name, entry in read_temperature_record()["temperatures"].items()}


def shipped_entry(name: str) -> dict[str, Any]:
    """The record's entry of the shipped checkpoint ``name``, read from the record now (it may have been re-fitted since import)."""
    entries = read_temperature_record()["temperatures"]
    if name not in entries:
        raise PredictorError(f"no fitted temperature for {name!r}; calibrated: {sorted(entries)}")
    return entries[name]


def shipped_temperature(name: str) -> float:
    """The temperature fitted for the shipped checkpoint ``name`` (``"senseexpo-s"``, ``"unet-s"``, ``"lama-s"``)."""
    return float(shipped_entry(name)["temperature"])


def calibrated_names() -> list[str]:
    """The registered names of the calibrated shipped models (``"<name>-calibrated"``)."""
    return [name + CALIBRATED_SUFFIX for name in SHIPPED_TEMPERATURES]


def stale_temperature(name: str, entry: dict[str, Any]) -> str | None:
    """Why the record ``entry`` of shipped checkpoint ``name`` does not fit the installed checkpoint (None when it does)."""
    from senseexpo_gym.atomic import content_sha256
    from senseexpo_gym.predictors.pretrained import PRETRAINED, pretrained_checkpoint_path

    if name not in PRETRAINED:
        return f"the temperature record names {name!r}, which is no shipped checkpoint ({sorted(PRETRAINED)})"
    filename, _ = PRETRAINED[name]
    if entry["checkpoint"] != filename:
        return f"the temperature of {name!r} was fitted on {entry['checkpoint']!r}, but {name!r} ships {filename!r}"
    actual = content_sha256(pretrained_checkpoint_path(name))
    if entry["checkpoint_sha256"] != actual:
        return (f"the temperature of {name!r} was fitted on checkpoint sha256 {entry['checkpoint_sha256']}, but the shipped {filename} "
                f"is sha256 {actual} (retrained?); re-fit it with '{UPDATE_COMMAND}'")
    return None


def load_calibrated(name: str, device: str = "cpu") -> Predictor:
    """The shipped predictor ``name`` (or ``"<name>-calibrated"``) with its fitted temperature, named ``"<name>-calibrated"``.

    Refuses (:class:`PredictorError`) a checkpoint whose content hash is not the one its temperature was fitted on.
    """
    from senseexpo_gym.predictors.pretrained import PRETRAINED, pretrained_checkpoint_path
    from senseexpo_gym.predictors.torch_predictor import TorchPredictor

    base = name[: -len(CALIBRATED_SUFFIX)] if name.endswith(CALIBRATED_SUFFIX) else name
    entry = shipped_entry(base)
    problem = stale_temperature(base, entry)
    if problem is not None:
        raise PredictorError(problem)
    _, arch = PRETRAINED[base]
    return TorchPredictor.from_checkpoint(pretrained_checkpoint_path(base), device=device, name=base + CALIBRATED_SUFFIX,
                                          expected_arch=arch, temperature=float(entry["temperature"]))
