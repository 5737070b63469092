"""Datasets: one MCAP file per (scene, noise, seed) plus a manifest, deterministic and resumable.

(Just over 500 lines: the plan, the manifest and its checksums, resuming and reading back are
one file format; the executor, store and lock are already in :mod:`harness.runner`.)

``generate_dataset`` plans the files (deterministic names), skips those already present
with the checksum the manifest records, simulates the rest in parallel (seeds of one scene
and noise level share one ``simulate_batch`` call per task) and rewrites ``manifest.json``
and ``manifest.csv`` atomically after every finished task, so an interrupted run resumes
where it stopped. ``load_dataset`` reads the manifest back and verifies every checksum.

Determinism: the noise of a file depends only on its seed (``numpy.random.default_rng``),
the MuJoCo rollout of one scene is the same whatever the batch, and the MCAP writer
records nothing time-dependent (the header holds only the library name; message times
are the sample times), so the same arguments give the same bytes, for the data files and
for the manifest (rows in plan order, no timestamps), with the same library versions.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

from harness import runner
from harness.config.pipeline import MPC_COMPLEX
from harness.config.studies import STUDIES
from harness.data.atomic import write_text
from harness.runner import Progress, sha256_file

MANIFEST_JSON = "manifest.json"
MANIFEST_CSV = "manifest.csv"
#: Layout version of the manifest (independent of the MCAP format version of the files).
MANIFEST_VERSION = 1
MANIFEST_KIND = "modal_harness.dataset"
#: Most files one task writes (:attr:`harness.config.studies.TaskSizing.dataset_files`).
MAX_FILES_PER_TASK = STUDIES.tasks.dataset_files
#: Fewest tasks per worker where there are files enough (see ``_tasks``).
TASKS_PER_WORKER = STUDIES.tasks.tasks_per_worker
#: Exact modes below this MPC count as complex in the truth summary (the one low-MPC
#: threshold, :data:`harness.config.pipeline.MPC_COMPLEX`).
COMPLEX_MPC = MPC_COMPLEX


class DatasetError(ValueError):
    """A dataset folder that does not match its manifest; the message names the file."""


@dataclass(frozen=True)
class SceneSpec:
    """A scene name and the keywords its factory gets (sorted, hashable)."""

    name: str
    params: tuple[tuple[str, object], ...] = ()

    @property
    def kwargs(self) -> dict[str, object]:
        return dict(self.params)

    @property
    def label(self) -> str:
        """File-name part: ``chain`` or ``random-n4-seed2``."""
        return "-".join([self.name, *(f"{k}{_token(v)}" for k, v in self.params)])


@dataclass(frozen=True)
class ManifestRow:
    """One file of a dataset: what was simulated, a truth summary and its checksum.

    ``scene_params`` are the factory keywords (``{}`` for the defaults); ``noise`` the
    measurement noise fraction of the RMS; ``n_samples`` per test. The truth summary is of
    the exact complex modes: ``freq_*_hz`` = |lambda| / 2 pi, ``zeta_*`` damping ratios,
    ``mpc_min`` and ``n_complex_modes`` (MPC < 0.85) at the sensors. ``format_version`` is
    the MCAP format version of the file (docs/mcap-format.md).
    """

    file: str
    scene: str
    scene_params: dict
    noise: float
    seed: int
    n_samples: int
    dt: float
    n_tests: int
    n_inputs: int
    n_outputs: int
    n_modes: int
    freq_min_hz: float
    freq_max_hz: float
    zeta_min: float
    zeta_max: float
    mpc_min: float
    n_complex_modes: int
    bytes: int
    sha256: str
    format_version: str

    def __hash__(self) -> int:
        # scene_params is a dict; a file is identified by its name and bytes
        return hash((self.file, self.sha256))


_ROW_FIELDS = tuple(f.name for f in fields(ManifestRow))


@dataclass(frozen=True)
class GenerateResult:
    """What :func:`generate_dataset` did: the manifest path, files written and kept."""

    manifest: Path
    generated: tuple[str, ...]
    skipped: tuple[str, ...]


@dataclass(frozen=True)
class Dataset:
    """A verified dataset folder: its manifest rows and a reader for each experiment.

    Iterating yields ``(row, experiment)`` pairs in manifest order, reading one file at a
    time (an experiment of the truss is ~10 MB in memory).
    """

    root: Path
    rows: tuple[ManifestRow, ...]
    arguments: dict
    versions: dict

    def __len__(self) -> int:
        return len(self.rows)

    def path(self, row: ManifestRow | int | str) -> Path:
        """Path of a row (a row, its index or its file name)."""
        return self.root / self._row(row).file

    def read(self, row: ManifestRow | int | str):
        """The :class:`harness.Experiment` of a row, via :func:`harness.read_experiment`."""
        from harness.data.mcap_io import read_experiment

        return read_experiment(self.path(row))

    def experiments(self) -> Iterator[tuple[ManifestRow, object]]:
        """``(row, experiment)`` for every file, in manifest order."""
        for row in self.rows:
            yield row, self.read(row)

    __iter__ = experiments

    def select(self, scene: str | None = None, noise: float | None = None,
               seed: int | None = None) -> tuple[ManifestRow, ...]:
        """Rows matching every given field."""
        return tuple(r for r in self.rows
                     if (scene is None or r.scene == scene)
                     and (noise is None or r.noise == float(noise))
                     and (seed is None or r.seed == int(seed)))

    def _row(self, row: ManifestRow | int | str) -> ManifestRow:
        if isinstance(row, ManifestRow):
            return row
        if isinstance(row, int):
            return self.rows[row]
        for r in self.rows:
            if r.file == row:
                return r
        raise KeyError(f"{row!r} is not a file of the dataset in {self.root}")


# --------------------------------------------------------------------------- arguments

def _token(v: object) -> str:
    text = str(v).lower() if isinstance(v, bool) else str(v)
    return "".join(ch if ch.isalnum() or ch in "._" else "_" for ch in text)


def _parse_value(text: str) -> object:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_scene(spec: str | SceneSpec | tuple[str, Mapping[str, object]]) -> SceneSpec:
    """A scene spec from ``"name"``, ``"name:key=value:key=value"`` or ``(name, kwargs)``.

    Raises
    ------
    ValueError
        For an unknown scene, a malformed ``key=value`` or keywords the factory refuses.
    """
    import scenes

    if isinstance(spec, SceneSpec):
        name, kw = spec.name, spec.kwargs
    elif isinstance(spec, str):
        name, *parts = spec.strip().split(":")
        kw = {}
        for part in parts:
            key, sep, value = part.partition("=")
            if not sep or not key.strip():
                raise ValueError(f"scene {spec!r}: expected name:key=value[:key=value], got "
                                 f"{part!r}")
            kw[key.strip()] = _parse_value(value.strip())
    else:
        name, kw = spec[0], dict(spec[1])
    scenes.load(name, **kw)  # validates the name and keywords now, not in a worker later
    return SceneSpec(name, tuple(sorted(kw.items())))


def _noise_list(noise_levels: Sequence[float]) -> tuple[float, ...]:
    out = []
    for n in noise_levels:
        v = float(n)
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"noise levels must be non-negative fractions of the RMS, got {n!r}")
        out.append(v)
    if not out:
        raise ValueError("need at least one noise level")
    if len(set(out)) != len(out):
        raise ValueError(f"noise levels repeat: {list(noise_levels)}")
    return tuple(out)


def _seed_list(seeds: int | Sequence[int]) -> tuple[int, ...]:
    if isinstance(seeds, int):
        if seeds < 1:
            raise ValueError(f"seeds must be a positive count, got {seeds}")
        return tuple(range(seeds))
    out = tuple(int(s) for s in seeds)
    if not out or len(set(out)) != len(out) or min(out) < 0:
        raise ValueError(f"seeds must be distinct non-negative integers, got {list(seeds)}")
    return out


def file_name(scene: SceneSpec, noise: float, seed: int) -> str:
    """Deterministic file name, e.g. ``chain__noise0.01__seed2.mcap``."""
    return f"{scene.label}__noise{float(noise)!r}__seed{int(seed)}.mcap"


@dataclass(frozen=True)
class _Item:
    scene: SceneSpec
    noise: float
    seed: int
    file: str


def plan(scene_specs: Sequence, noise_levels: Sequence[float],
         seeds: int | Sequence[int]) -> tuple[_Item, ...]:
    """Every file of the dataset, scene-major, then noise, then seed."""
    specs = tuple(parse_scene(s) for s in scene_specs)
    if not specs:
        raise ValueError("need at least one scene")
    if len(set(specs)) != len(specs):
        raise ValueError(f"scenes repeat: {[s.label for s in specs]}")
    items = tuple(_Item(s, n, seed, file_name(s, n, seed))
                  for s in specs for n in _noise_list(noise_levels) for seed in _seed_list(seeds))
    names = [i.file for i in items]
    if len(set(names)) != len(names):
        raise ValueError("two scene specs map to the same file names; give distinct parameters")
    return items


def _arguments(items: Sequence[_Item]) -> dict:
    specs = list(dict.fromkeys(i.scene for i in items))
    return {"scenes": [{"name": s.name, "params": s.kwargs} for s in specs],
            "noise": list(dict.fromkeys(i.noise for i in items)),
            "seeds": list(dict.fromkeys(i.seed for i in items))}


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("modal-harness", "mujoco", "mcap", "numpy", "zstandard"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


# --------------------------------------------------------------------------- the work

def _truth_summary(scene) -> dict:
    t = scene.truth()
    f = t.frequencies_hz
    z = t.damping_ratios
    return {"n_modes": int(f.size), "freq_min_hz": float(f.min()), "freq_max_hz": float(f.max()),
            "zeta_min": float(z.min()), "zeta_max": float(z.max()),
            "mpc_min": float(t.mpc.min()), "n_complex_modes": int((t.mpc < COMPLEX_MPC).sum())}


def _clean_task(spec: SceneSpec) -> tuple:
    """Worker: the one noise-free run of a scene every file of it shares, and its truth
    summary (:mod:`harness.studies.trials`)."""
    from threadpoolctl import threadpool_limits

    import scenes
    from harness.studies.trials import clean_run

    with threadpool_limits(limits=1, user_api="blas"):
        scene = scenes.load(spec.name, **spec.kwargs)
        return clean_run(scene), _truth_summary(scene)


def _generate_task(task: tuple) -> list[dict]:
    """Worker: write the files of one scene: its shared run plus each file's noise.

    Returns the manifest rows (plain dicts: they cross process boundaries).
    """
    from harness.data.mcap_io import FORMAT_VERSION, write_experiment
    from harness.studies.trials import with_noise

    name, params, (clean, summary), entries, out = task
    rows = []
    for noise, seed, file in entries:
        exp = with_noise(clean, noise, seed)
        path = write_experiment(Path(out) / file, exp)
        rows.append({
            "file": file, "scene": name, "scene_params": dict(params), "noise": noise,
            "seed": seed, "n_samples": int(exp.tests[0].y.shape[0]), "dt": float(exp.dt),
            "n_tests": len(exp.tests), "n_inputs": len(exp.inputs),
            "n_outputs": len(exp.outputs), **summary,
            "bytes": path.stat().st_size, "sha256": sha256_file(path),
            "format_version": FORMAT_VERSION,
        })
    return rows


def _tasks(todo: Sequence[_Item], out: Path, workers: int,
           runs: Mapping[SceneSpec, object]) -> list[tuple]:
    """Tasks of at most :data:`MAX_FILES_PER_TASK` files of one scene, at least
    :data:`TASKS_PER_WORKER` per worker where there are files enough (every worker busy
    to the end). The split does not change a byte: each file depends only on its seed."""
    groups: dict[SceneSpec, list[_Item]] = {}
    for it in todo:
        groups.setdefault(it.scene, []).append(it)
    size = max(1, min(MAX_FILES_PER_TASK,
                      math.ceil(len(todo) / (TASKS_PER_WORKER * max(1, workers)))))
    tasks = []
    for spec, items in groups.items():
        for k in range(0, len(items), size):
            chunk = items[k:k + size]
            tasks.append((spec.name, spec.kwargs, runs[spec],
                          tuple((i.noise, i.seed, i.file) for i in chunk), str(out)))
    return tasks


def _row_from_dict(d: Mapping) -> ManifestRow:
    missing = [k for k in _ROW_FIELDS if k not in d]
    if missing:
        raise DatasetError(f"manifest row {d.get('file', '?')!r} lacks {', '.join(missing)}")
    return ManifestRow(**{k: d[k] for k in _ROW_FIELDS})


def _manifest_csv(rows: Sequence[Mapping]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_ROW_FIELDS)
    for r in rows:
        w.writerow([json.dumps(r[k], sort_keys=True) if k == "scene_params"
                    else repr(r[k]) if isinstance(r[k], float) else r[k] for k in _ROW_FIELDS])
    return buf.getvalue()


def _write_manifest(out: Path, items: Sequence[_Item], rows: Mapping[str, dict],
                    versions: dict) -> Path:
    ordered = [rows[i.file] for i in items if i.file in rows]  # plan order: deterministic
    doc = {"kind": MANIFEST_KIND, "manifest_version": MANIFEST_VERSION,
           "complete": len(ordered) == len(items), "n_planned": len(items),
           "arguments": _arguments(items), "versions": versions, "files": ordered}
    # CSV first: manifest.json is the authority, and written last it never lists a row the
    # CSV lacks
    write_text(out / MANIFEST_CSV, _manifest_csv(ordered))
    return write_text(out / MANIFEST_JSON, json.dumps(doc, indent=1, sort_keys=True) + "\n")


def _read_manifest(out: Path) -> dict:
    path = out / MANIFEST_JSON
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path} is not valid JSON ({exc})") from None
    if doc.get("kind") != MANIFEST_KIND or doc.get("manifest_version") != MANIFEST_VERSION:
        raise DatasetError(f"{path} is not a modal_harness dataset manifest version "
                           f"{MANIFEST_VERSION} (kind {doc.get('kind')!r}, version "
                           f"{doc.get('manifest_version')!r})")
    return doc


def _reusable(out: Path, items: Sequence[_Item], versions: dict) -> dict[str, dict]:
    """Rows of files already present with their recorded checksum (resume)."""
    if not (out / MANIFEST_JSON).exists():
        return {}
    doc = _read_manifest(out)
    if doc["arguments"] != json.loads(json.dumps(_arguments(items))):
        raise ValueError(f"{out} holds a dataset made with other arguments "
                         f"({json.dumps(doc['arguments'])}); use another output folder or "
                         "remove it")
    if doc.get("versions") != versions:
        # same bytes need the same simulator and writer: never mix versions in one dataset
        raise ValueError(f"{out} was generated with {doc.get('versions')}, this environment "
                         f"has {versions}; use another output folder")
    keep = {}
    for row in doc["files"]:
        path = out / row["file"]
        if path.exists() and sha256_file(path) == row["sha256"]:
            keep[row["file"]] = row
    return keep


def generate_dataset(scenes: Sequence, noise_levels: Sequence[float],
                     seeds: int | Sequence[int], out: str | os.PathLike,
                     scheduler: str | None = None, workers: int | None = None,
                     progress: Progress | bool | None = None) -> GenerateResult:
    """Simulate one MCAP file per (scene, noise, seed) into ``out`` with a manifest.

    Each scene is simulated once; every file of it is that run plus its own measurement
    noise, drawn from ``numpy.random.default_rng(seed)`` exactly as a simulation of that
    seed draws it (:mod:`harness.studies.trials`), so the bytes do not depend on the split.

    Parameters
    ----------
    scenes : scene specs: names, ``"name:key=value:..."`` strings (e.g. ``"random:n=4"``)
        or ``(name, kwargs)`` pairs.
    noise_levels : measurement noise fractions of the channel RMS.
    seeds : a count N (seeds 0..N-1) or explicit seeds.
    out : dataset folder (created); files already there with the checksum the manifest
        records are kept, everything else of the plan is (re)generated. One run at a time
        holds the folder (a second raises :class:`harness.runner.FolderBusy`); the
        temporary files a killed run left are removed.
    scheduler : None for a local process pool, ``"local"`` for a Dask ``LocalCluster``,
        or a Dask scheduler address (``"tcp://host:8786"``; the workers need
        ``modal-harness`` installed and ``out`` on a shared file system: they write the
        files, this process writes the manifest).
    workers : processes of the local pool or cluster (default: the CPU count, at most 2
        on this machine class); 1 runs in this process.
    progress : called with one line per finished file (:data:`harness.runner.Progress`).

    Returns
    -------
    GenerateResult with the manifest path and the files generated and skipped.
    """
    items = plan(scenes, noise_levels, seeds)
    out = Path(out)
    workers = int(workers) if workers is not None else max(1, min(2, os.cpu_count() or 1))
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    backend = runner.choose_backend(scheduler, workers, default="processes")
    say = runner.as_progress(progress)
    with runner.folder_lock(out, "dataset"):
        runner.clean_stale_temps(out)
        versions = _versions()
        rows = _reusable(out, items, versions)
        todo = [i for i in items if i.file not in rows]
        skipped = tuple(i.file for i in items if i.file in rows)
        say(f"{len(items)} file(s) planned, {len(skipped)} already present, generating "
            f"{len(todo)} on {backend.description}")
        manifest = _write_manifest(out, items, rows, versions)
        generated: list[str] = []

        def finish(_task: tuple, new_rows: list[dict]) -> None:
            for r in new_rows:
                rows[r["file"]] = r
                generated.append(r["file"])
                say(f"[{len(rows)}/{len(items)}] {r['file']}")
            _write_manifest(out, items, rows, versions)  # after every task: resumable

        if todo:
            with runner.open_runner(backend) as r:
                specs = list(dict.fromkeys(i.scene for i in todo))
                runs: dict[SceneSpec, object] = {}
                r.map(_clean_task, specs, lambda spec, run: runs.__setitem__(spec, run))
                # one copy of each scene's run per worker, not one per task
                runs = {spec: r.share(run) for spec, run in runs.items()}
                r.map(_generate_task, _tasks(todo, out, r.workers, runs), finish)
        manifest = _write_manifest(out, items, rows, versions)
    return GenerateResult(manifest, tuple(generated), skipped)


def load_dataset(path: str | os.PathLike, verify: bool = True) -> Dataset:
    """Read a dataset folder's manifest and verify every file's SHA-256.

    Raises
    ------
    DatasetError
        When the manifest is missing or incomplete, a file is missing, or a file's checksum
        does not match the manifest (the message names the file).
    """
    root = Path(path)
    if not (root / MANIFEST_JSON).exists():
        raise DatasetError(f"{root} has no {MANIFEST_JSON}; generate it with "
                           "generate_dataset(..., out=root) or the dataset command")
    doc = _read_manifest(root)
    if not doc.get("complete"):
        raise DatasetError(f"{root}: dataset incomplete ({len(doc['files'])} of "
                           f"{doc.get('n_planned')} files); re-run the same 'modal-harness "
                           "dataset' command to resume")
    rows = tuple(_row_from_dict(d) for d in doc["files"])
    if verify:
        for r in rows:
            p = root / r.file
            if not p.exists():
                raise DatasetError(f"{p}: file listed in the manifest is missing")
            digest = sha256_file(p)
            if digest != r.sha256:
                raise DatasetError(f"{p}: checksum mismatch (manifest sha256 {r.sha256}, "
                                   f"file {digest}); the file was modified or corrupted - "
                                   "delete it and re-run the dataset command to regenerate")
    return Dataset(root, rows, doc["arguments"], doc.get("versions", {}))


__all__ = ["Dataset", "DatasetError", "GenerateResult", "ManifestRow", "SceneSpec",
           "file_name", "generate_dataset", "load_dataset", "parse_scene", "plan",
           "sha256_file"]
