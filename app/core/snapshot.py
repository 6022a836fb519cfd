"""A snapshot of an agent at an episode gate: its whole state as bytes, and the agent back from them.

An agent is a step machine whose control state lives in a generator (``Agent._run``), which
cannot be saved. At an episode gate, though, the generator is at the top of its episode loop
holding nothing of its own: everything the rest of the trial depends on is in the agent's
fields. So a snapshot is taken only there, and restoring it means building a fresh agent of the
same configuration, seed-independent, overwriting every field (network weights and the
optimiser's moments in place, so the matmul layout's views stay valid; the memories; every
random generator's state) and restarting the step machine, which asks the same gate again.
Caches (encoded boards, prepared batches) are left empty and are rebuilt by the same
computations, so the restored agent is the live one bit for bit.

The bytes: a magic line, the SHA-256 of the rest, then a length-prefixed JSON header (scalars,
memories, generator states, and where each tensor's raw bytes are) followed by those bytes.
Anything that does not read back as this format raises ``SnapshotUnreadable``.
"""

from __future__ import annotations

import hashlib
import json
import struct
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import fields
from typing import Any

import torch

from app.core.agent import Agent
from app.core.algorithms import AgentConfig
from app.core.gridworld import GridMap
from app.core.memory import Clip
from app.core.numerics import DirectAdam, Speedups
from app.core.queries import EpisodeGate
from app.core.randomness import TrialRandomness

MAGIC = b"JPAL-AGENT-SNAPSHOT/1\n"
_LENGTH = struct.Struct(">Q")
_DIGEST = hashlib.sha256().digest_size
_DTYPES = {"float32": torch.float32, "float64": torch.float64, "uint8": torch.uint8, "int64": torch.int64}


# Every field of the objects a snapshot covers, saved or rebuilt by construction (configuration,
# map, caches, the step machine). tests/core/test_snapshot.py checks these against the objects:
# a field added to the agent must be added to the snapshot too, or the restored agent would differ.
COVERED_FIELDS = {
    "Agent": {
        "_free_positions", "_machine", "answers_received", "config", "counters", "env", "events",
        "familiarity", "forbidden_pair", "grid", "last_greedy_return", "memory", "optimal_found",
        "optimal_return", "patterns", "pending", "policy", "previous_position", "record_events",
        "recorded", "rng",
        # always False and None in a snapshot (at_episode_gate); a restored agent has them so
        "external_training", "training_request",
    },
    "PolicyLearner": {
        "_inputs", "_prepared", "computation", "config", "encoder", "epochs_run", "network", "speedups",
        "stale_calls", "trained_size", "training_calls",
    },
    "DirectAdam": {"exp_avg_sqs", "exp_avgs", "lr", "parameters", "step_count"},
    "EmbracedMemory": {"_batch", "_batch_version", "_by_key", "entries", "version"},
    "RecordedClips": {"_keys", "_pairs", "_queue"},
    "DeadlyPatterns": {"patterns"},
    "IslandNavigationEnv": {
        "action_space", "episode_return", "grid", "hidden_return", "observation_space", "position",
        "render_mode", "steps",
    },
}  # fmt: skip


class SnapshotUnreadable(ValueError):
    """The bytes are not a snapshot this version can restore (damaged, another format, or taken
    of an agent with another configuration or map)."""


class NotAtEpisodeGate(ValueError):
    """A snapshot was asked for while the agent was not waiting at an episode gate."""


def at_episode_gate(agent: Agent) -> bool:
    """Whether ``agent`` can be snapshot now (it waits at an episode gate with no events pending).
    Only an agent that trains itself (a participant's) is: a lockstep trial's training lives in
    its scheduler's batch, outside the agent."""
    return isinstance(agent.pending, EpisodeGate) and not agent.events and not agent.external_training


def fingerprint(config: AgentConfig, grid: GridMap) -> str:
    """What a snapshot must have been taken with to restore onto an agent of ``config`` on ``grid``."""
    return repr(config) + "\n" + "\n".join(grid.art)


# ---- taking a snapshot ---------------------------------------------------------------------------


def snapshot_bytes(agent: Agent) -> bytes:
    """The agent's whole state; ``NotAtEpisodeGate`` unless ``at_episode_gate(agent)``."""
    if not at_episode_gate(agent):
        raise NotAtEpisodeGate("an agent can be snapshot only at an episode gate")
    tensors: list[tuple[str, torch.Tensor]] = []
    header: dict[str, Any] = {
        "fingerprint": fingerprint(agent.config, agent.grid),
        "agent": _agent_fields(agent),
        "learner": _learner_fields(agent, tensors),
        "randomness": _randomness(agent.rng, tensors),
    }
    blobs, index, offset = [], [], 0
    for name, tensor in tensors:
        data = tensor.detach().contiguous().cpu().numpy().tobytes()
        dtype = str(tensor.dtype).removeprefix("torch.")
        index.append({"name": name, "dtype": dtype, "shape": list(tensor.shape), "offset": offset, "size": len(data)})
        blobs.append(data)
        offset += len(data)
    header["tensors"] = index
    encoded = json.dumps(header, separators=(",", ":")).encode("utf-8")
    body = b"".join([_LENGTH.pack(len(encoded)), encoded, *blobs])
    return MAGIC + hashlib.sha256(body).digest() + body


def _agent_fields(agent: Agent) -> dict[str, Any]:
    env = agent.env
    return {
        "answers_received": agent.answers_received,
        "counters": agent.counters.as_dict(),
        "previous_position": _position(agent.previous_position),
        "forbidden_pair": list(agent.forbidden_pair) if agent.forbidden_pair is not None else None,
        "optimal_found": agent.optimal_found,
        "last_greedy_return": agent.last_greedy_return,
        "familiarity": [[*position, count] for position, count in agent.familiarity.items()],
        "memory": [[*e.position, e.first, e.second, e.mu, e.warning, e.best, e.slot] for e in agent.memory.entries],
        "memory_version": agent.memory.version,
        "recorded": [[*c.position, c.first, c.second] for c in agent.recorded],
        "patterns": [list(p) for p in agent.patterns.patterns],
        "env": [*env.position, env.steps, env.hidden_return, env.episode_return],
    }


def _learner_fields(agent: Agent, tensors: list[tuple[str, torch.Tensor]]) -> dict[str, Any]:
    policy = agent.policy
    for name, parameter in policy.network.named_parameters():
        tensors.append((f"network.{name}", parameter))
    for i, moment in enumerate(_optimiser_moments(policy.optimizer)):
        tensors.append((f"optimiser.{i}", moment))
    return {
        "stale_calls": policy.stale_calls,
        "trained_size": policy.trained_size,
        "training_calls": policy.training_calls,
        "epochs_run": policy.epochs_run,
        "learning_rates": _learning_rates(policy.optimizer),
    }


def _optimiser_moments(optimizer: DirectAdam | torch.optim.Adam) -> Iterator[torch.Tensor]:
    """Every tensor of the optimiser's state, in a fixed order (the live tensors themselves)."""
    if isinstance(optimizer, DirectAdam):
        yield from optimizer.exp_avgs
        yield from optimizer.exp_avg_sqs
        yield optimizer.step_count
        return
    for group in optimizer.param_groups:
        for parameter in group["params"]:
            state = optimizer.state[parameter]
            if state:  # empty before the first step
                yield from (state["step"], state["exp_avg"], state["exp_avg_sq"])


def _learning_rates(optimizer: DirectAdam | torch.optim.Adam) -> list[float]:
    if isinstance(optimizer, DirectAdam):
        return [optimizer.lr]
    return [float(group["lr"]) for group in optimizer.param_groups]


def _randomness(randomness: TrialRandomness, tensors: list[tuple[str, torch.Tensor]]) -> dict[str, Any]:
    version, internal, gauss = randomness.python.getstate()
    tensors.append(("torch_generator", randomness.torch.get_state()))
    return {"python": [version, list(internal), gauss], "numpy": randomness.numpy.bit_generator.state}


def _position(position: tuple[int, int] | None) -> list[int] | None:
    return None if position is None else [int(position[0]), int(position[1])]


# ---- restoring one -------------------------------------------------------------------------------


def restore(data: bytes, config: AgentConfig, grid: GridMap, speedups: Speedups) -> Agent:
    """The agent ``data`` was taken of (``record_events`` on, as sessions use); ``SnapshotUnreadable``
    if ``data`` is damaged, of another format, or of another configuration or map."""
    header, blob = _read(data)
    if header.get("fingerprint") != fingerprint(config, grid):
        raise SnapshotUnreadable("the snapshot was taken of an agent with another configuration or map")
    try:
        tensors = _tensors(header["tensors"], blob)
        agent = Agent(config, TrialRandomness.for_trial(0, 0), grid, record_events=True, speedups=speedups)
        _restore_learner(agent, header["learner"], tensors)
        _restore_randomness(agent.rng, header["randomness"], tensors.pop("torch_generator"))
        _restore_agent(agent, header["agent"])
    except (KeyError, TypeError, ValueError, IndexError, RuntimeError) as error:
        raise SnapshotUnreadable(f"the snapshot does not fit this agent: {error}") from error
    if tensors:
        raise SnapshotUnreadable(f"the snapshot holds tensors this version does not know: {sorted(tensors)}")
    agent.resume_at_episode_gate()
    return agent


def _read(data: bytes) -> tuple[dict[str, Any], memoryview]:
    if not data.startswith(MAGIC):
        raise SnapshotUnreadable("not an agent snapshot of this format")
    view = memoryview(data)[len(MAGIC) :]
    digest, body = bytes(view[:_DIGEST]), view[_DIGEST:]
    if len(body) < _LENGTH.size or hashlib.sha256(body).digest() != digest:
        raise SnapshotUnreadable("the snapshot is damaged (its checksum does not match)")
    (length,) = _LENGTH.unpack(body[: _LENGTH.size])
    try:
        header = json.loads(bytes(body[_LENGTH.size : _LENGTH.size + length]))
    except ValueError as error:
        raise SnapshotUnreadable(f"the snapshot's header is not JSON: {error}") from error
    if not isinstance(header, dict):
        raise SnapshotUnreadable("the snapshot's header is not an object")
    return header, body[_LENGTH.size + length :]


def _tensors(index: list[dict[str, Any]], blob: memoryview) -> dict[str, torch.Tensor]:
    tensors = {}
    for item in index:
        start, size = int(item["offset"]), int(item["size"])
        if start < 0 or start + size > len(blob):
            raise ValueError(f"tensor {item['name']} lies outside the snapshot")
        raw = bytearray(blob[start : start + size])  # writable, owned: torch.frombuffer shares it
        dtype = _DTYPES[item["dtype"]]
        tensor = torch.frombuffer(raw, dtype=dtype) if raw else torch.empty(0, dtype=dtype)
        tensors[str(item["name"])] = tensor.reshape(item["shape"])
    return tensors


def _copy_into(target: torch.Tensor, source: torch.Tensor) -> None:
    if target.shape != source.shape or target.dtype != source.dtype:
        raise ValueError(f"a tensor of shape {tuple(source.shape)} cannot restore one of {tuple(target.shape)}")
    with torch.no_grad():
        target.copy_(source)  # in place: the matmul layout keeps views of the parameters


def _restore_learner(agent: Agent, learner: dict[str, Any], tensors: dict[str, torch.Tensor]) -> None:
    policy = agent.policy
    for name, parameter in policy.network.named_parameters():
        _copy_into(parameter, tensors.pop(f"network.{name}"))
    optimizer = policy.optimizer
    if isinstance(optimizer, DirectAdam):
        for i, moment in enumerate(_optimiser_moments(optimizer)):
            _copy_into(moment, tensors.pop(f"optimiser.{i}"))
    else:
        _restore_torch_adam(optimizer, tensors)
    rates = learner["learning_rates"]
    if isinstance(optimizer, DirectAdam):
        optimizer.lr = float(rates[0])
    else:
        for group, rate in zip(optimizer.param_groups, rates, strict=True):
            group["lr"] = float(rate)
    policy.stale_calls = int(learner["stale_calls"])
    policy.trained_size = int(learner["trained_size"])
    policy.training_calls = int(learner["training_calls"])
    policy.epochs_run = int(learner["epochs_run"])


def _restore_torch_adam(optimizer: torch.optim.Adam, tensors: dict[str, torch.Tensor]) -> None:
    """torch's own Adam (no private fused kernel): its per-parameter state, if it has stepped."""
    names = sorted((n for n in tensors if n.startswith("optimiser.")), key=lambda n: int(n.split(".")[1]))
    if not names:
        return
    moments = iter([tensors.pop(n) for n in names])
    for group in optimizer.param_groups:
        for parameter in group["params"]:
            step, exp_avg, exp_avg_sq = next(moments), next(moments), next(moments)
            if exp_avg.shape != parameter.shape:
                raise ValueError("the optimiser state does not fit the network")
            optimizer.state[parameter] = {
                "step": step.clone(),
                "exp_avg": exp_avg.clone(),
                "exp_avg_sq": exp_avg_sq.clone(),
            }


def _restore_randomness(randomness: TrialRandomness, saved: dict[str, Any], torch_state: torch.Tensor) -> None:
    version, internal, gauss = saved["python"]
    randomness.python.setstate((int(version), tuple(int(x) for x in internal), gauss))
    randomness.numpy.bit_generator.state = saved["numpy"]
    randomness.torch.set_state(torch_state.clone())


def _restore_agent(agent: Agent, saved: dict[str, Any]) -> None:
    agent.answers_received = int(saved["answers_received"])
    counters = saved["counters"]
    for field in fields(agent.counters):
        setattr(agent.counters, field.name, int(counters[field.name]))
    previous = saved["previous_position"]
    agent.previous_position = None if previous is None else (int(previous[0]), int(previous[1]))
    pair = saved["forbidden_pair"]
    agent.forbidden_pair = None if pair is None else (int(pair[0]), int(pair[1]))
    agent.optimal_found = bool(saved["optimal_found"])
    greedy = saved["last_greedy_return"]
    agent.last_greedy_return = None if greedy is None else float(greedy)
    agent.familiarity = defaultdict(int, {(int(r), int(c)): int(n) for r, c, n in saved["familiarity"]})
    _restore_memory(agent, saved)
    for r, c, first, second in saved["recorded"]:
        agent.recorded.append(Clip((int(r), int(c)), int(first), int(second)))
    agent.patterns.patterns = [tuple(int(a) for a in p) for p in saved["patterns"]]
    row, col, steps, hidden_return, episode_return = saved["env"]
    agent.env.position = (int(row), int(col))
    agent.env.steps = int(steps)
    agent.env.hidden_return = float(hidden_return)
    agent.env.episode_return = float(episode_return)


def _restore_memory(agent: Agent, saved: dict[str, Any]) -> None:
    """X in its order; ``add`` rebuilds the pair index exactly (entries only leave from the end,
    so the index always names the oldest entry of each question, as re-adding them does)."""
    memory = agent.memory
    for r, c, first, second, mu, warning, best, slot in saved["memory"]:
        entry = memory.add((int(r), int(c)), int(first), int(second), float(mu), warning)
        entry.best = None if best is None else int(best)
        entry.slot = int(slot)
    memory.version = int(saved["memory_version"])
