"""``vfish track`` over an archive: many inputs, one Poses CSV each, on every core or on a Dask cluster.

- **Inputs.** Each path given is a video, a recording (folder or segment), a TIFF stack, a folder of
  images or a pattern; a folder that is none of these stands for every input below it (a folder of
  sessions: each ``recording`` in it). :func:`expand` lists them, in a stable order.
- **Outputs.** One CSV per input in the output folder, named by the input's path relative to the
  inputs' common parent, ``/`` turned into ``__`` and a video's suffix dropped
  (``sessions/a/recording`` and ``sessions/b/recording`` give ``a__recording.csv``, ``b__recording.csv``).
  Two inputs that would take one name are refused before anything starts.
- **Resumable.** An output whose sidecar says ``complete`` for the same input is skipped; any other (a
  run that was killed half-way) is tracked again from the start.
- **Parallel.** ``-j N`` processes (default one per core), each tracking one input at a time and decoding
  with one thread; one progress bar over the frames of all inputs. The parent loads the tracker's
  compiled code once and forks the workers while it runs no other thread, so they inherit it instead of
  each importing and loading it again (about 1.3 s of a core per worker on the 2-core VM); with other
  threads running it spawns them instead. ``--cluster ADDRESS`` sends the same
  jobs to a ``dask.distributed`` scheduler instead (optional extra ``vfish[cluster]``); the workers write
  the CSVs, so the output folder must be on a disk they share. Workers started with ``--preload
  tracker.archive`` load the tracker as they start (:func:`dask_setup`). The tracking is the same code with the
  same inputs, so the CSVs are the same byte for byte either way.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from pathlib import Path

from rig.errors import CommandError, VfishError
from rig.recording import segments
from rig.video import IMAGE_SUFFIXES, VideoReader

log = logging.getLogger(__name__)

VIDEO_SUFFIXES = (".mkv", ".avi", ".mp4", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".raw", ".tif", ".tiff")


def expand(paths) -> list[str]:
    """The inputs that ``paths`` name (see the module docstring), each once, in order."""
    out: list[str] = []
    for p in paths:
        out += _expand_one(Path(p)) if Path(p).is_dir() else [str(p)]
    seen = set()
    return [p for p in out if not (p in seen or seen.add(p))]


def _expand_one(d: Path) -> list[str]:
    if segments(d) or any(f.suffix.lower() in IMAGE_SUFFIXES for f in d.iterdir() if f.is_file()):
        return [str(d)]
    found = []
    for f in sorted(d.iterdir()):
        if f.is_dir():
            found += _expand_one(f)
        elif f.suffix.lower() in VIDEO_SUFFIXES:
            found.append(str(f))
    return found


def output_names(inputs: list[str]) -> list[str]:
    """The CSV file name of each input: its path below the inputs' common parent, ``/`` as ``__``."""
    absolute = [Path(os.path.abspath(p)) for p in inputs]
    parent = Path(os.path.commonpath([str(p.parent) for p in absolute])) if absolute else Path(".")
    names = []
    for p in absolute:
        rel = p.relative_to(parent)
        if p.suffix.lower() in VIDEO_SUFFIXES and not p.is_dir():
            rel = rel.with_suffix("")
        names.append("__".join(rel.parts) + ".csv")
    taken = {}
    for name, src in zip(names, inputs):
        if name in taken:
            raise CommandError(f"{taken[name]} and {src} would both be written to {name}: track them into different folders")
        taken[name] = src
    return names


def is_done(output: Path, source: str) -> bool:
    """Whether ``output`` is a finished Poses CSV of ``source`` (its sidecar says so)."""
    sidecar = output.with_suffix(".json")
    if not output.exists() or not sidecar.exists():
        return False
    try:
        meta = json.loads(sidecar.read_text())
    except (OSError, ValueError):
        return False
    return bool(meta.get("complete")) and meta.get("source") == source


def run_job(job: dict, progress=None) -> dict:
    """Track one input (in a worker process or on a Dask worker): ``job`` has ``input``, ``output``,
    ``config`` (a path or None), ``bones``, ``fps``, ``max_frames``. Errors come back as ``error``."""
    import cv2

    from rig.config import load_config
    from tracker.cli import fish_for, track_file

    cv2.setNumThreads(1)
    try:
        config = load_config(job["config"])
        fish = fish_for(config, job["bones"])
        report = progress.put if progress is not None else None
        result = track_file(job["input"], job["output"], config, fish, job["fps"], None, job["max_frames"],
                            threads=1, progress=report)
    except VfishError as exc:
        return {"input": job["input"], "output": job["output"], "error": str(exc), "frames": 0, "found": 0, "failed": {}}
    result["failed"] = {int(k): v for k, v in result["failed"].items()}
    return result


def _count(source: str) -> int:
    try:
        with VideoReader(source) as r:
            return r.count
    except VfishError as exc:
        raise CommandError(str(exc)) from None


def track_many(paths, output, args, config, fish) -> int:
    """``vfish track`` with several inputs or an output folder; returns the exit status (0; 1 when frames
    failed to decode; 2 when an input could not be tracked)."""
    inputs = expand(paths)
    if not inputs:
        raise CommandError(f"{' '.join(map(str, paths))}: no video, recording or image sequence there")
    out_dir = Path(output)
    if out_dir.suffix.lower() == ".csv":
        raise CommandError(f"-o {output}: several inputs need an output folder, not a .csv file")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandError(f"-o {output}: cannot make the folder ({exc.strerror})") from None
    names = output_names(inputs)
    jobs, skipped = [], []
    for src, name in zip(inputs, names):
        target = out_dir / name
        if is_done(target, src):
            skipped.append(src)
            continue
        jobs.append({"input": src, "output": str(target), "config": args.config, "bones": args.bones,
                     "fps": args.fps, "max_frames": args.max_frames})
    totals = {j["input"]: _count(j["input"]) for j in jobs}  # also opens each input: bad ones refused up front
    total = sum(min(t, args.max_frames) if args.max_frames else t for t in totals.values())
    bar = _Bar(None if args.no_progress else total, len(jobs))
    if skipped:
        print(f"{len(skipped)} of {len(inputs)} inputs already tracked into {out_dir}: skipped", file=sys.stderr)
    # the longest first, so no job is left running alone at the end while the other cores wait
    order = sorted(jobs, key=lambda j: -(totals[j["input"]] or 0))
    try:
        if not jobs:
            results = []
        elif args.cluster:
            results = _run_cluster(order, args.cluster, bar)
        else:
            results = _run_local(order, args.jobs or os.cpu_count() or 1, bar, config, fish)
        by_input = {r["input"]: r for r in results}
        results = [by_input[j["input"]] for j in jobs]
    finally:
        bar.close()
    status = 0
    for r in results:
        if r.get("error"):
            print(f"{r['input']}: {r['error']}", file=sys.stderr)
            status = 2
            continue
        n, found = r["frames"], r["found"]
        print(f"{r['output']}: {n} frames, fish found in {found} ({100.0 * found / max(1, n):.1f} %)")
        if r["failed"]:
            from tracker.video import ranges

            print(f"{r['input']}: {len(r['failed'])} frames failed to decode: {ranges(r['failed'])}", file=sys.stderr)
            status = max(status, 1)
    return status


class _Bar:
    """The progress bar over all frames, made at its first :meth:`update` or :meth:`show`: the workers are
    forked first, before tqdm starts its monitor thread. ``total`` None: no bar."""

    def __init__(self, total, n_jobs: int):
        self.total, self.n_jobs, self.bar = total, n_jobs, None

    def show(self):
        if self.bar is None and self.total is not None:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total or None, unit="frame", desc=f"tracking {self.n_jobs} inputs", file=sys.stderr,
                            dynamic_ncols=True)
        return self.bar

    def update(self, n):
        if self.show() is not None:
            self.bar.update(n)

    def close(self):
        if self.bar is not None:
            self.bar.close()


class _Counter:
    """Progress of in-process tracking: straight to the bar."""

    def __init__(self, bar):
        self.bar = bar

    def put(self, n):
        self.bar.update(n)


def load_tracker(config, fish) -> None:
    """Import the tracker and load its compiled code (numba's disk cache) in this process, by tracking a
    drawn fish the way the tracker node warms up: forked workers then start with it loaded."""
    import cv2

    from tracker.pipeline import warm_up

    cv2.setNumThreads(1)  # no OpenCV thread pool in a process that forks
    warm_up(config.tracker, fish)


def dask_setup(worker=None) -> None:
    """``dask worker ADDRESS --preload tracker.archive``: each worker loads the tracker as it starts, not at
    its first job (about 1.3 s of a core on the 2-core VM)."""
    from rig.config import load_config

    config = load_config(None)
    load_tracker(config, config.fish)


def start_method() -> str:
    """How ``-j N`` starts its workers: ``fork`` while this process runs no other thread (a thread's lock
    held at the fork would stay held in the child), else ``spawn``."""
    import multiprocessing as mp
    import threading

    return "fork" if threading.active_count() == 1 and "fork" in mp.get_all_start_methods() else "spawn"


_progress = None  # a worker's queue of frame counts for the bar (set by _init_worker)


def _init_worker(progress) -> None:
    global _progress
    _progress = progress


def _run_in_worker(job: dict) -> dict:
    return run_job(job, _progress)


def _run_local(jobs, n_jobs: int, bar, config=None, fish=None) -> list[dict]:
    if n_jobs <= 1 or len(jobs) == 1:
        bar.show()
        return [run_job(j, _Counter(bar)) for j in jobs]
    import multiprocessing as mp
    import queue as queue_mod
    from concurrent.futures import ProcessPoolExecutor, wait

    method = start_method()
    if method == "fork" and config is not None:
        load_tracker(config, fish)  # once here, not once per worker
    ctx = mp.get_context(method)
    progress = ctx.Queue()

    def drain():
        while True:
            try:
                n = progress.get_nowait()
            except queue_mod.Empty:
                return
            bar.update(n)

    with ProcessPoolExecutor(max_workers=min(n_jobs, len(jobs)), mp_context=ctx, initializer=_init_worker,
                             initargs=(progress,)) as pool:
        futures = [pool.submit(_run_in_worker, j) for j in jobs]  # the first submit starts every worker
        bar.show()
        pending = set(futures)
        while pending:
            _, pending = wait(pending, timeout=0.2)
            drain()
    drain()
    progress.close()
    return [f.result() for f in futures]


def _run_cluster(jobs, address: str, bar) -> list[dict]:
    try:
        from distributed import Client, Queue
    except ImportError:
        raise CommandError("--cluster needs dask.distributed: pip install 'vfish[cluster]'") from None
    try:
        client = Client(address, timeout=30)
    except (OSError, TimeoutError) as exc:
        raise CommandError(f"--cluster {address}: cannot reach the scheduler ({exc})") from None
    try:
        bar.show()
        progress = Queue(f"vfish-track-{os.getpid()}", client=client)
        futures = client.map(run_job, jobs, progress=progress, pure=False)
        while not all(f.done() for f in futures):
            time.sleep(0.2)
            _drain(progress, bar)
        _drain(progress, bar)
        return client.gather(futures)
    finally:
        client.close()


def _drain(progress, bar) -> None:
    try:
        n = progress.qsize()
        if n:
            for v in progress.get(batch=n):
                bar.update(v)
    except Exception as exc:  # noqa: BLE001 - progress is cosmetic; the results say what happened
        log.debug("progress from the cluster: %s", exc)
