"""The whole data flow of a training run, wired in one place.

    actors --TrajectoryChunk--> zenrl/<run>/traj/<actor>  --> learner
    learner --Weights--> zenrl/<run>/weights                --> actors
    learner --Progress--> zenrl/<run>/progress  (backpressure) --> actors
    learner --RunConfig--> zenrl/<run>/config  (for actors started on other machines)
    learner --Stop--> zenrl/<run>/control                   --> actors
    every role --Metrics--> zenrl/<run>/metrics/<role>/<id>  --> watchers

``inprocess`` runs all of it serially on one Zenoh session (no socket): each
actor publishes a chunk, the learner takes it at once. ``processes`` runs the
learner and each actor in its own spawned process over loopback TCP.
"""
from __future__ import annotations

import json
import multiprocessing as mp
import secrets
import socket
import sys
import time
from pathlib import Path

import torch

from actors.actor import Actor
from actors.envs import env_info
from algos import TrainConfig, get_algorithm
from learner.learner import LearnerLoop
from learner.run_files import write_json
from protocol import RunConfig, check_run_id, encode_run_config, keys_for
from protocol.session import DEFAULT_LISTEN, open_session, reliable_publisher

from .options import config_from_dict


class TrainingError(RuntimeError):
    pass


def prepare(cfg: TrainConfig) -> TrainConfig:
    """Validate everything and fill in the run id and directory, before any process starts."""
    cfg.validate()
    get_algorithm(cfg.algo)
    env_info(cfg.env_id)  # raises for an unknown or unsupported env id
    if not cfg.run_id:
        cfg.run_id = f"{cfg.algo}-{secrets.token_hex(4)}"
    check_run_id(cfg.run_id)
    if not cfg.run_dir:
        cfg.run_dir = str(Path("runs") / f"{cfg.algo}-seed{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}-{cfg.run_id[-8:]}")
    Path(cfg.run_dir).mkdir(parents=True, exist_ok=True)
    write_json(Path(cfg.run_dir) / "config.json", cfg.to_dict())
    return cfg


def train(cfg: TrainConfig) -> dict:
    cfg = prepare(cfg)
    if cfg.mode == "inprocess":
        return run_inprocess(cfg)
    return run_processes(cfg)


def run_inprocess(cfg: TrainConfig) -> dict:
    algorithm = get_algorithm(cfg.algo)
    torch.set_num_threads(cfg.torch_threads)
    with open_session(config_file=cfg.zenoh_config or None) as session:
        actors = [Actor(cfg, algorithm, session, i, cfg.actors) for i in range(cfg.actors)]
        learner = LearnerLoop(cfg, algorithm, session, Path(cfg.run_dir))
        idle_rounds = 0
        while not learner.done():
            acted = False
            for actor in actors:
                actor.poll_learner()
                if actor.has_credit():
                    actor.run_chunk()
                    acted = True
                learner.poll()  # one session delivers synchronously: the chunk is already queued
            idle_rounds = 0 if acted else idle_rounds + 1
            if idle_rounds > 10_000:  # serial mode has no one else to wait for
                raise TrainingError("in-process actors have no credit and the learner has nothing to do")
        return learner.finish("inprocess", cfg.actors)


# --- processes mode ---------------------------------------------------------------

def choose_listen(requested: str) -> str:
    """The requested endpoint; by default 127.0.0.1:7447, or a free port when that one is taken."""
    if requested:
        return requested
    host, port = "127.0.0.1", int(DEFAULT_LISTEN.rsplit(":", 1)[1])
    if not _port_free(host, port):
        with socket.socket() as s:
            s.bind((host, 0))
            port = s.getsockname()[1]
        print(f"zenrl: {DEFAULT_LISTEN} is taken; the learner listens on tcp/{host}:{port}", file=sys.stderr)
    return f"tcp/{host}:{port}"


def _port_free(host: str, port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind((host, port))
            return True
        except OSError:
            return False


def run_processes(cfg: TrainConfig) -> dict:
    listen = choose_listen(cfg.listen)
    cfg.listen = listen
    write_json(Path(cfg.run_dir) / "config.json", cfg.to_dict())
    (Path(cfg.run_dir) / "endpoint.txt").write_text(listen + "\n")
    print(f"zenrl: run {cfg.run_id}, learner on {listen}, {cfg.actors} actor process(es), run dir {cfg.run_dir}",
          flush=True)
    ctx = mp.get_context("spawn")  # a process forked after a Zenoh session opened would hang
    learner = ctx.Process(target=learner_main, args=(cfg.to_dict(), listen), name="zenrl-learner")
    learner.start()
    actors = [ctx.Process(target=actor_main, args=(cfg.to_dict(), listen, i), name=f"zenrl-actor-{i}", daemon=True)
              for i in range(cfg.actors)]
    for actor in actors:
        actor.start()
    try:
        learner.join()
    finally:
        for actor in actors:
            actor.join(timeout=5)
            if actor.is_alive():
                actor.terminate()
                actor.join(timeout=5)
        if learner.is_alive():
            learner.terminate()
            learner.join(timeout=5)
    if learner.exitcode != 0:
        raise TrainingError(f"the learner exited with code {learner.exitcode}; see its output above")
    return json.loads((Path(cfg.run_dir) / "summary.json").read_text())


def learner_main(config: dict, listen: str, connect: str = "") -> None:
    """A learner process: listens on ``listen``, learns until the budget or the solve, then evaluates."""
    cfg = config_from_dict(config)
    torch.set_num_threads(cfg.torch_threads)
    algorithm = get_algorithm(cfg.algo)
    with open_session(listen=[listen] if listen else [], connect=[connect] if connect else [],
                      config_file=cfg.zenoh_config or None) as session:
        config_pub = reliable_publisher(session, keys_for(cfg.run_id).config)
        encoded_config = encode_run_config(RunConfig(cfg.run_id, cfg.to_dict()))
        learner = LearnerLoop(cfg, algorithm, session, Path(cfg.run_dir))
        last_config = 0.0
        while not learner.done():
            learner.poll(max_wait_s=0.05)
            if time.monotonic() - last_config > 1.0:
                config_pub.put(encoded_config)
                last_config = time.monotonic()
        summary = learner.finish(cfg.mode, cfg.actors)
        for _ in range(3):  # Stop is tiny; repeat it so an actor mid-reconnect still hears it
            learner.stop_actors()
            time.sleep(0.05)
    print_summary(summary)


def actor_main(config: dict, connect: str, actor_id: int) -> None:
    """An actor process: connects to the learner and acts until it says Stop."""
    cfg = config_from_dict(config)
    torch.set_num_threads(1)
    with open_session(connect=[connect], config_file=cfg.zenoh_config or None) as session:
        Actor(cfg, get_algorithm(cfg.algo), session, actor_id, cfg.actors).run()


def print_summary(summary: dict) -> None:
    solved = (f"solved at {summary['solved_wall_s']:.1f} s / {summary['solved_env_steps']:,} env steps"
              if summary["solved"] else "not solved")
    evaluation = (f"greedy eval {summary['eval_mean']:.1f} +/- {summary['eval_std']:.1f} over "
                  f"{summary['eval_episodes']} episodes" if summary["eval_episodes"] else "no evaluation")
    print(f"[{summary['algo']}] {summary['env_id']} seed {summary['seed']} ({summary['mode']}): {solved}; "
          f"{evaluation}; {summary['env_steps']:,} env steps in {summary['wall_s']:.1f} s "
          f"({summary['env_steps_per_s']:,.0f}/s)", flush=True)
    print(json.dumps(summary, indent=2), flush=True)
