"""Independent, indexed episodes run in this process or on Ray workers, gathered in index order.

A run (``hvp evaluate``, ``hvp collect``) hands a job to :func:`run_episodes`. The job is built
in the driver and, with Ray, pickled to every worker, where ``open()`` builds what the episodes
share (a simulator, a planner) once and ``run(state, i)`` plays episode ``i``; everything an
episode depends on comes from its index (a :class:`~.sceneplan.ScenePlan` entry, a seed), so
the same index gives the same episode on whichever worker runs it. What the workers return
travels back to the driver, which alone writes files (``on_result``): on a cluster the files
land where the command was typed.

One worker (and no address) is the in-process loop of old; Ray is imported only for more. A
worker that dies (its process killed, its node lost) has its episode handed to another worker,
and a new worker takes its place; no episode is run to completion twice. Ctrl-C stops the
workers and returns what had finished (``Outcome.interrupted``).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

from ..errors import HvpError

#: how often one episode may lose its worker before the run gives up on it
MAX_TRIES = 3
#: the object store of a local Ray instance: results are fetched as they come (an episode with
#: images at the policy's size is a few MB)
LOCAL_OBJECT_STORE_BYTES = 256 * 2 ** 20


class EpisodeJob(Protocol):
    def open(self) -> Any:
        """In the worker, once: build what every episode of the worker shares."""

    def run(self, state: Any, index: int) -> Any:
        """Episode ``index`` (a picklable result)."""

    def close(self, state: Any) -> None:
        """Release what ``open`` built (the in-process path; a Ray worker's process just ends)."""


@dataclass
class Outcome:
    results: dict[int, Any]  # episode index -> result, for every episode that finished
    workers: int
    retried: list[dict] = field(default_factory=list)  # {"episode": i, "reason": why its worker was lost}
    interrupted: bool = False

    def in_order(self) -> list:
        return [self.results[i] for i in sorted(self.results)]

    def retried_with(self, seed_of: Callable[[int], int]) -> list[dict]:
        """``retried``, each with its episode's scene seed (``seed_of(index)``), for a summary."""
        return [{**r, "seed": int(seed_of(r["episode"]))} for r in self.retried]


def add_worker_arguments(parser) -> None:
    """``--workers N`` and ``--ray-address ADDR`` on an argparse (sub)parser: every command
    that plays episodes takes them the same way."""
    parser.add_argument("--workers", type=int, default=1,
                        help="play the episodes on N Ray workers, each with its own simulator (default 1: in this "
                             "process, Ray not started); the same files and rows as one process")
    parser.add_argument("--ray-address", metavar="ADDR", default=None,
                        help="run the workers on the Ray cluster at ADDR (host:port, or auto for the one `ray start` "
                             "began on this machine) instead of a private local Ray instance")


def check_workers(workers: int, address: str | None) -> None:
    if workers < 1:
        raise HvpError(f"--workers must be >= 1, got {workers}")
    if address is not None and not address.strip():
        raise HvpError("--ray-address is empty; give host:port, or auto for the cluster `ray start` began here")


def uses_ray(workers: int, address: str | None) -> bool:
    return workers > 1 or address is not None


def run_episodes(job: EpisodeJob, count: int, workers: int = 1, address: str | None = None,
                 on_result: Callable[[int, Any], None] | None = None, desc: str = "episodes",
                 progress: bool = True, postfix: Callable[[list], dict] | None = None) -> Outcome:
    """Episodes ``0 .. count-1`` of ``job``: in this process (``workers`` 1, no ``address``) or on
    ``workers`` Ray workers (a local Ray instance, or the cluster at ``address``).

    Args:
        on_result: called in this process with (index, result) as each episode finishes (in the
            order they finish), e.g. to write its file at once; what it returns is kept in the
            result's place (so that a run need not hold every episode's images).
        postfix: results kept so far (in index order) -> the progress bar's postfix.
    Raises:
        HvpError: a worker could not be started, or one episode lost its worker MAX_TRIES times;
            an error raised by an episode itself is raised as it is.
    """
    from tqdm import tqdm
    check_workers(workers, address)
    outcome = Outcome({}, workers)
    bar = tqdm(total=count, desc=desc, unit="ep", file=sys.stderr, disable=not progress)

    def say(message: str) -> None:
        tqdm.write(message, file=sys.stderr)

    def finished(i, result):
        outcome.results[i] = on_result(i, result) if on_result is not None else result
        bar.update(1)
        if postfix is not None:
            bar.set_postfix(**postfix(outcome.in_order()))
    try:
        if uses_ray(workers, address):
            _run_on_ray(job, count, workers, address, finished, outcome, say)
        else:
            state = job.open()
            try:
                for i in range(count):
                    finished(i, job.run(state, i))
            finally:
                job.close(state)
    except KeyboardInterrupt:
        outcome.interrupted = True
    finally:
        bar.close()
    return outcome


class _Worker:
    """One Ray actor: the job's shared state, built once, and its episodes one at a time."""

    def __init__(self, job):
        self.job = job
        self.state = job.open()

    def run(self, index: int):
        return self.job.run(self.state, index)


def connect_ray(address: str | None, workers: int) -> bool:
    """Connect to Ray (True when this call did and so must disconnect). No address: a private
    local instance of ``workers`` CPUs on the loopback interface, never a cluster that happens to
    run here."""
    import logging

    import ray
    if ray.is_initialized():  # a caller's own connection (a test's cluster, a notebook)
        return False
    if address:
        ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
    else:
        ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False,
                 object_store_memory=LOCAL_OBJECT_STORE_BYTES, _node_ip_address="127.0.0.1",
                 logging_level=logging.WARNING)
    return True


def _run_on_ray(job, count: int, workers: int, address, finished, outcome: Outcome, say) -> None:
    from collections import deque

    import ray
    from ray.exceptions import ObjectLostError, RayActorError, RayTaskError, WorkerCrashedError
    started = connect_ray(address, workers)
    actors = {}
    try:
        cpus = ray.cluster_resources().get("CPU", 0)
        if cpus < workers:
            raise HvpError(f"the Ray cluster has {cpus:g} CPUs; --workers {workers} needs one each")
        remote = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(_Worker)
        pending = deque(range(count))
        tries: dict[int, int] = {}
        inflight = {}  # object ref -> (worker slot, episode index)

        def feed(slot):
            if pending:
                i = pending.popleft()
                inflight[actors[slot].run.remote(i)] = (slot, i)
        for slot in range(workers):
            actors[slot] = remote.remote(job)
            feed(slot)
        while inflight:
            [ref], _ = ray.wait(list(inflight), num_returns=1)
            slot, i = inflight.pop(ref)
            try:
                result = ray.get(ref)
            except RayTaskError as err:  # the episode itself raised: the run's error, as in-process
                raise (err.cause if isinstance(err.cause, Exception) else err) from None
            except (RayActorError, WorkerCrashedError, ObjectLostError) as err:
                if getattr(err, "actor_init_failed", False):
                    raise HvpError(f"a Ray worker could not set up its episodes: {err}") from None
                tries[i] = tries.get(i, 0) + 1
                reason = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}".rstrip(": ")
                if tries[i] >= MAX_TRIES:
                    raise HvpError(f"episode {i} lost its worker {tries[i]} times; last: {reason}") from None
                outcome.retried.append({"episode": i, "reason": reason})
                say(f"worker {slot} was lost ({reason}); episode {i} is retried on another worker")
                ray.kill(actors[slot])
                pending.appendleft(i)
                actors[slot] = remote.remote(job)  # a fresh worker in its place
                feed(slot)
                continue
            finished(i, result)
            feed(slot)
    finally:
        for actor in actors.values():
            ray.kill(actor)
        if started:
            ray.shutdown()
