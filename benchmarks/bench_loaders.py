"""Load time per map format at 0.1 m (median over the real files), against the bare file decode of the same files.

The baseline is what any loader must pay anyway: reading and decoding the file
(``cv2.imdecode`` for images, ``np.load``, ``json.loads``, ``yaml.safe_load`` + the image,
``ElementTree`` for XML). ``ratio`` = load_map time / baseline time, both measured in this run.

    python benchmarks/bench_loaders.py [--root PATH] [--repeats 3] [--xml-files 40]
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import yaml

from senseexpo_gym.loaders import data_root, list_collection, load_map, save_map


def best_time_s(action: Callable[[], object], repeats: int) -> float:
    """The fastest of ``repeats`` runs (the least disturbed by the other processes on the machine)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        action()
        times.append(time.perf_counter() - start)
    return min(times)


def decode_image(path: Path) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(path.read_bytes(), np.uint8), cv2.IMREAD_UNCHANGED)


def decode_ros(path: Path) -> np.ndarray:
    doc = yaml.safe_load(path.read_text())
    return decode_image(path.parent / doc["image"])


def decode_npz(path: Path) -> dict:
    with np.load(io.BytesIO(path.read_bytes())) as archive:
        return {key: archive[key] for key in archive.files}


def decode_kth_grid(path: Path) -> tuple:
    return np.load(path / "occ_map.npy"), np.load(path / "valid_space.npy")


def spread(paths: list[Path], count: int) -> list[Path]:
    """``count`` paths evenly spread over the sorted list (all of them when there are fewer)."""
    if len(paths) <= count:
        return paths
    return [paths[i] for i in np.linspace(0, len(paths) - 1, count).round().astype(int)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=None, help="data root (default: SENSEEXPO_DATA or ../shared/maps)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--xml-files", type=int, default=40, help="KTH XML floors timed (of 160), evenly spread")
    args = parser.parse_args()
    root = data_root(args.root)
    with tempfile.TemporaryDirectory(prefix="bench_loaders_") as scratch_name:
        run_benchmark(root, Path(scratch_name), args.repeats, args.xml_files)


def run_benchmark(root: Path, scratch: Path, repeats: int, xml_files: int) -> None:
    """Time every format and print the table."""
    # Files written by save_map from real maps, for the writer formats.
    sources = list_collection("mrpb", root) + list_collection("houseexpo", root)[::7]
    saved = {ext: [] for ext in (".npz", ".yaml", ".npy", ".png")}
    for index, path in enumerate(sources):
        grid = load_map(path)
        for ext in saved:
            saved[ext].append(save_map(grid, scratch / f"map{index}{ext}"))

    cases: list[tuple[str, list[Path], Callable[[Path], object], dict]] = [
        ("houseexpo-png", list_collection("houseexpo", root), decode_image, {}),
        ("houseexpo-json", list_collection("houseexpo-json", root), lambda p: json.loads(p.read_bytes()), {}),
        ("ros-map 10 cm (MRPB)", list_collection("mrpb", root), decode_ros, {}),
        ("ros-map 5 cm (MRPB)", list_collection("mrpb-5cm", root), decode_ros, {}),
        ("kth-grid", list_collection("kth", root), decode_kth_grid, {}),
        ("kth-xml", spread(list_collection("kth-xml", root), xml_files), ET.parse, {}),
        ("grid-archive .npz", saved[".npz"], decode_npz, {}),
        ("ros-map (saved)", saved[".yaml"], decode_ros, {}),
        ("raster .npy", saved[".npy"], lambda p: np.load(p), {"source_resolution_m": 0.1}),
        ("raster .png", saved[".png"], decode_image, {"source_resolution_m": 0.1}),
    ]

    print(f"data root: {root}; best of {repeats} per file; median over files; load_map(..., resolution_m=0.1)")
    header = f"{'format':<22} {'files':>5} {'load ms':>9} {'max ms':>8} {'decode ms':>10} {'ratio':>6}"
    print(header)
    print("-" * len(header))
    for name, paths, decode, options in cases:
        try:
            load_map(paths[0], **options)
        except ImportError as error:  # a loader of another module not available in this checkout
            print(f"{name:<22} {len(paths):>5}  unavailable: {error}")
            continue
        load_s = [best_time_s(lambda p=p: load_map(p, **options), repeats) for p in paths]
        decode_s = [best_time_s(lambda p=p: decode(p), repeats) for p in paths]
        load_ms, decode_ms = statistics.median(load_s) * 1e3, statistics.median(decode_s) * 1e3
        print(f"{name:<22} {len(paths):>5} {load_ms:>9.2f} {max(load_s) * 1e3:>8.1f} {decode_ms:>10.2f} {load_ms / decode_ms:>6.1f}")


if __name__ == "__main__":
    main()
