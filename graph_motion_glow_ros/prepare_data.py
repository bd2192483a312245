"""Prepare motion-capture data for training: BVH folder (or MoGlow npz) → one prepared npz.

Every clip is converted to the canonical representation (20 fps, metres, REP 103 axes,
causal root frame, controls) and assigned a deterministic split by performance group (or by file).
A JSON file with sanity statistics can be written next to it.

    prepare_data --bvh-dir DIR --out data/bandai.npz --json stats.json
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import multiprocessing
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np
from tqdm import tqdm

from . import cli_arguments as cli
from .cli_arguments import option
from .core.bvh import BvhError
from .core.clips import convert_bvh_file, find_bvh_files
from .core.dataset import (
    MOGLOW_UNITS_PER_METRE,
    SPLIT_BY,
    SPLITS,
    load_moglow_npz,
    save_prepared,
    split_of,
)
from .core.representation import (
    DEFAULT_HEADING_TIME_CONSTANT_S,
    Clip,
    integrate_controls,
    wrap_angle,
)
from .core.skeleton import DEFAULT_SKELETON, Skeleton

LOG = logging.getLogger("prepare_data")
MOGLOW_VALIDATION_CLIPS = 100  # MoGlow holds out the last 100 training clips for validation


def _convert_or_reason(path: Path, **settings: Any) -> Clip | str:
    try:
        return convert_bvh_file(path, **settings)
    except (BvhError, ValueError) as exc:
        return str(exc)


def convert_bvh_dir(
    directories: Path | Sequence[Path], skeleton: Skeleton, workers: int, **settings: Any
) -> tuple[list[Clip], list[dict[str, str]]]:
    """Convert every BVH file below one or more folders; bad files and second clips of one name
    (in any folder) are skipped and returned with the reason."""
    directories = [directories] if isinstance(directories, Path) else list(directories)
    files: list[Path] = []
    for directory in directories:
        found = find_bvh_files(directory)
        if not found:
            raise FileNotFoundError(f"{directory}: no .bvh files found")
        files += found
    convert = functools.partial(_convert_or_reason, skeleton=skeleton, **settings)
    clips: list[Clip] = []
    skipped: list[dict[str, str]] = []
    names: set[str] = set()
    with tqdm(total=len(files), unit="file", desc="converting", disable=None) as progress:
        if workers > 1:
            with multiprocessing.get_context("spawn").Pool(workers) as pool:
                results = list(_progress(pool.imap(convert, files, chunksize=8), progress))
        else:
            results = list(_progress(map(convert, files), progress))
    for path, result in zip(files, results):
        if isinstance(result, Clip) and result.name in names:
            result = f"{path}: duplicate clip name {result.name!r}"
        if isinstance(result, str):
            LOG.warning("skipping %s", result)
            skipped.append({"file": str(path), "reason": result})
        else:
            names.add(result.name)
            clips.append(result)
    return clips, skipped


def _progress(results: Iterable[Any], progress: tqdm) -> Iterator[Any]:
    for result in results:
        progress.update()
        yield result


def moglow_splits(paths: Sequence[Path], clip_counts: Sequence[int]) -> list[str]:
    """MoGlow's split: files named *test* → test; else the last 100 clips → val, the rest train."""
    splits: list[str] = []
    for path, count in zip(paths, clip_counts):
        if "test" in path.name:
            splits += ["test"] * count
        else:
            validation = min(MOGLOW_VALIDATION_CLIPS, count // 10)
            splits += ["train"] * (count - validation) + ["val"] * validation
    return splits


def dataset_stats(
    clips: Sequence[Clip], splits: Sequence[str], skeleton: Skeleton
) -> dict[str, Any]:
    """Sanity statistics of prepared clips (see docs/data.md)."""
    children = np.array([c for c, _ in skeleton.bones])
    parents = np.array([p for _, p in skeleton.bones])
    bone_std_mm, worst_clip = 0.0, ""
    integration_error, worst_integration, yaw_error = 0.0, "", 0.0
    foot_minima = []
    forward: dict[str, list[np.ndarray]] = defaultdict(list)
    yaw_rate: dict[str, list[np.ndarray]] = defaultdict(list)
    for clip in clips:
        joints = clip.joints.astype(np.float64)
        lengths = np.linalg.norm(joints[:, children] - joints[:, parents], axis=-1)
        std = float(lengths.std(axis=0).max()) * 1000.0
        if std >= bone_std_mm:
            bone_std_mm, worst_clip = std, clip.name
        root = integrate_controls(clip.controls, clip.fps, clip.root[0])
        position_error = float(np.linalg.norm(root[:, :2] - clip.root[:, :2], axis=-1).max())
        if position_error >= integration_error:
            integration_error, worst_integration = position_error, clip.name
        yaw_error = max(yaw_error, float(np.abs(wrap_angle(root[:, 2] - clip.root[:, 2])).max()))
        foot_minima.append(float(joints[:, list(skeleton.heels) + _toes(skeleton), 2].min()))
        forward[clip.label].append(clip.controls[:, 0])
        yaw_rate[clip.label].append(clip.controls[:, 2])
    return {
        "clips": len(clips),
        "frames": int(sum(c.num_frames for c in clips)),
        "fps": clips[0].fps if clips else None,
        "hours": round(sum(c.num_frames / c.fps for c in clips) / 3600.0, 4),
        "bone_length_std_mm_max": bone_std_mm,
        "bone_length_std_mm_max_clip": worst_clip,
        "root_integration_error_m_max": integration_error,
        "root_integration_error_m_max_clip": worst_integration,
        "root_integration_yaw_error_rad_max": yaw_error,
        "foot_min_height_m": _summary(foot_minima),
        "forward_speed_median_mps": {
            k: float(np.median(np.concatenate(v))) for k, v in sorted(forward.items())
        },
        "yaw_rate_mean_radps": {
            k: float(np.mean(np.concatenate(v))) for k, v in sorted(yaw_rate.items())
        },
        "labels": {k: len(v) for k, v in sorted(forward.items())},
        "splits": {s: sum(1 for x in splits if x == s) for s in SPLITS},
    }


def _toes(skeleton: Skeleton) -> list[int]:
    """Children of the heels (the toes), for the floor check."""
    return [j for j, p in enumerate(skeleton.parents) if p in skeleton.heels]


def _summary(values: Sequence[float]) -> dict[str, float] | None:
    if not values:
        return None
    array = np.asarray(values)
    return {
        "min": float(array.min()),
        "median": float(np.median(array)),
        "max": float(array.max()),
    }


def _directory_attribution(directory: Path) -> str:
    """The data set's README text, carried into the prepared file (licence and attribution)."""
    readme = directory / "README.md"
    return readme.read_text(encoding="utf-8", errors="replace") if readme.is_file() else ""


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows defaults, except where there is none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        return action.help if action.default is None else super()._get_help_string(action)


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``prepare_data``."""
    parser = argparse.ArgumentParser(
        prog="prepare_data",
        description=(
            "Convert motion capture into one prepared training file (npz): every clip "
            "resampled\nto --fps, in metres and REP 103 axes (x forward, y left, z up), with a "
            "causal root\nframe, controls (forward m/s, left m/s, yaw rate rad/s) and a "
            "deterministic\ntrain/val/test split by performance group (--split-by). Bad BVH files "
            "are skipped with a warning and listed in the\nstatistics (--json). See docs/data.md."
        ),
        epilog=(
            "example:\n  python -m graph_motion_glow_ros.prepare_data \\\n      --bvh-dir "
            "../shared/data/bandai-namco-locomotion ../shared/data/bandai-namco-gestures \\\n     "
            " --out data/bandai.npz --json data/bandai.json"
        ),
        formatter_class=_HelpFormatter,
    )
    cli.add_options(parser.add_mutually_exclusive_group(required=True), SOURCE_OPTIONS)
    cli.add_options(parser, OUTPUT_OPTIONS + CONVERSION_OPTIONS + SPLIT_OPTIONS + OTHER_OPTIONS)
    return parser


# the options of build_parser, in the order of --help
SOURCE_OPTIONS = (  # one of them, required
    option(
        "--bvh-dir",
        "folder(s) searched recursively for .bvh files (clip names must be unique)",
        type=Path,
        nargs="+",
    ),
    option(
        "--moglow-npz",
        "MoGlow all_locomotion_{train,test}_20fps.npz file(s); files named *test* form the test "
        "split",
        type=Path,
        nargs="+",
    ),
)
OUTPUT_OPTIONS = (
    option("--out", "prepared npz file to write", type=Path, required=True),
    cli.json_file("also write statistics (JSON) to this file"),
)
CONVERSION_OPTIONS = (
    option(
        "--skeleton", "skeleton name in config/skeletons or a YAML path", default=DEFAULT_SKELETON
    ),
    option("--fps", "output frame rate (resampled by time)", type=float, default=20.0),
    option("--scale", "metres per BVH unit (0.01 = centimetres)", type=float, default=0.01),
    option("--up-axis", "vertical axis of the BVH files", choices=["y", "z"], default="y"),
    option(
        "--heading-time-constant",
        "time constant (s) of the causal facing-direction smoother",
        type=float,
        default=DEFAULT_HEADING_TIME_CONSTANT_S,
    ),
)
SPLIT_OPTIONS = (
    *(
        option(
            f"--{name}-fraction",
            f"fraction of groups (or files) in {name}",
            type=float,
            default=0.1,
        )
        for name in ("val", "test")
    ),
    option(
        "--split-by",
        "group: every take of one (dataset, content, style) performance on one side (measures "
        "generalisation); file: by file name (repeat takes on both sides; history only)",
        choices=SPLIT_BY,
        default="group",
    ),
)
OTHER_OPTIONS = (
    option(
        "--moglow-units-per-metre",
        "MoGlow length units per metre (an unverified estimate)",
        type=float,
        default=MOGLOW_UNITS_PER_METRE,
    ),
    option("--workers", "conversion processes (1 = no multiprocessing)", type=int, default=2),
    option(
        "--attribution",
        "licence/attribution text stored in the file; if omitted, the text of BVH_DIR/README.md",
    ),
)


Prepared = tuple[list[Clip], list[str], list[dict[str, str]], dict[str, Any]]


def _prepare_bvh(args: argparse.Namespace, skeleton: Skeleton) -> Prepared:
    """Clips, splits, skipped files and source description of one or more BVH folders."""
    clips, skipped = convert_bvh_dir(
        args.bvh_dir,
        skeleton,
        args.workers,
        **cli.values(args, "fps", "scale", "up_axis"),
        heading_time_constant_s=args.heading_time_constant,
    )
    splits = [
        split_of(c.name, args.val_fraction, args.test_fraction, args.split_by) for c in clips
    ]
    attribution = args.attribution
    if attribution is None:
        attribution = "\n\n".join(_directory_attribution(d) for d in args.bvh_dir).strip()
    source = {
        "kind": "bvh",
        "path": [str(d) for d in args.bvh_dir],
        **cli.values(args, "scale", "up_axis"),
        "heading_time_constant_s": args.heading_time_constant,
        **cli.values(args, "split_by", "val_fraction", "test_fraction"),
        "attribution": attribution,
    }
    return clips, splits, skipped, source


def _prepare_moglow(args: argparse.Namespace, skeleton: Skeleton) -> Prepared:
    """Clips, splits, (no) skipped files and source description of MoGlow npz files."""
    per_file = [
        load_moglow_npz(p, skeleton, fps=args.fps, units_per_metre=args.moglow_units_per_metre)
        for p in args.moglow_npz
    ]
    source = {
        "kind": "moglow_npz",
        "path": [str(p) for p in args.moglow_npz],
        "units_per_metre": args.moglow_units_per_metre,
        "attribution": args.attribution or "",
    }
    clips = [c for group in per_file for c in group]
    return clips, moglow_splits(args.moglow_npz, [len(g) for g in per_file]), [], source


def main(argv: Sequence[str] | None = None) -> int:
    """Convert the clips that ``argv`` names and write the prepared npz file; the exit status."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    started = time.perf_counter()
    try:
        skeleton = Skeleton.load(args.skeleton)
        prepare = _prepare_bvh if args.bvh_dir is not None else _prepare_moglow
        clips, splits, skipped, source = prepare(args, skeleton)
        if not clips:
            raise ValueError("no clip could be converted")
        source.update(
            fps=args.fps,
            skeleton=skeleton.name,
            modified="converted by graph_motion_glow_ros.prepare_data",
        )
        content_hash = save_prepared(args.out, clips, skeleton, source, splits)
    except (OSError, ValueError) as exc:
        LOG.error("%s", exc)
        return 1
    stats = dataset_stats(clips, splits, skeleton)
    stats.update(
        skipped=skipped,
        seconds=round(time.perf_counter() - started, 2),
        out=str(args.out),
        content_hash=content_hash,
    )
    LOG.info(
        "wrote %s: %d clips, %d frames, %d skipped, %.1f s",
        args.out,
        stats["clips"],
        stats["frames"],
        len(skipped),
        stats["seconds"],
    )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(stats, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
