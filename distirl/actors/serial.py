"""Serial backend: every actor's logic in this process, no Ray; fragments still cross the wire codec.

Its checkpoints resume bit for bit: besides the learner's state they hold, under ``"sampling"``, every sampler's
state (env copies, observations, episode accumulators, counters, RNG), torch's global generator (which the samplers'
``policy.act`` draws from), the round-robin index, the admission and wire counters and the learner's recent episode
returns. Where that cannot be captured (an env :mod:`distirl.envs.snapshot` does not support, or a checkpoint taken
in the middle of an update, as on an interrupt) the section says ``exact: False`` and why, a warning is logged, and
a resumed run restores the learner only: its samplers start fresh episodes.
"""
from __future__ import annotations

import logging
import time
from collections import Counter, deque
from typing import Any

import torch

from distirl.envs.snapshot import SnapshotError
from distirl.nets.checkpoint import checkpoint_bytes, load_checkpoint
from distirl.rl.admission import SEQ_STRIDE, AdmissionGate, FragmentSpec, rejection_counters
from distirl.rl.offpolicy import make_learner
from distirl.rl.rollout import Sampler
from distirl.transport.channel import FrameDecoder, TransportConfig, fragment_message, message_limit
from distirl.transport.wire import encode

log = logging.getLogger(__name__)


class SerialBackend:
    """Round-robin samplers feeding one learner through encode -> decode -> admission, like the Ray path."""

    def __init__(self, *, learner_kwargs: dict[str, Any], sampler_kwargs: list[dict[str, Any]], spec: FragmentSpec,
                 transport: TransportConfig = TransportConfig(), stall_timeout_s: float = 300.0) -> None:
        self.learner = make_learner(**learner_kwargs)
        self._sampler_kwargs = sampler_kwargs
        self.samplers = [Sampler(**kw) for kw in sampler_kwargs]
        self.decoder = FrameDecoder(message_limit(transport, spec.expected_bytes()))
        self.gate = AdmissionGate(spec, self.learner.check_behaviour)
        self.stall_timeout_s = stall_timeout_s
        self.restarts = 0
        self._next = 0
        self._busy = False          # inside train_step: samplers and learner may be half-way
        self._warned = False
        self.broadcast()

    def train_step(self) -> dict[str, Any]:
        """Sample until a batch is ready, then update; a RuntimeError when nothing is admitted for
        ``stall_timeout_s``."""
        deadline = time.monotonic() + self.stall_timeout_s
        self._busy = True
        while not self.learner.ready():
            if time.monotonic() > deadline:
                raise RuntimeError(f"no fragment admitted for {self.stall_timeout_s:.0f} s: rejected "
                                   f"{dict(self.decoder.rejected)} at the wire, "
                                   f"{dict(self.gate.rejected)} at admission")
            i = self._next
            self._next = (i + 1) % len(self.samplers)
            try:
                fragment = self.samplers[i].sample()
            except Exception as exc:  # a failed worker is rebuilt, as Ray would restart it
                log.warning("worker %d failed (%s); restarting it", i, exc)
                self.samplers[i].close()
                old_seq = self.samplers[i].seq
                self.samplers[i] = Sampler(**dict(self._sampler_kwargs[i], fail_at_step=-1))
                # like a restarted Ray worker: sequence numbers go on above the old incarnation's
                self.samplers[i].seq = (old_seq // SEQ_STRIDE + 1) * SEQ_STRIDE
                self.samplers[i].set_weights(self.learner.version, self.learner.weights())
                self.restarts += 1
                continue
            received = self.decoder.accept(encode(fragment_message(fragment)))
            if received is not None and self.gate.admit(received, self.learner.version):
                self.learner.add(received)
                deadline = time.monotonic() + self.stall_timeout_s
        metrics = self.learner.update()
        self._busy = False
        metrics.update(rejection_counters(self.decoder.rejected, self.gate.rejected), restarts=self.restarts)
        return metrics

    def broadcast(self) -> None:
        """Give every sampler the learner's current weights."""
        weights = self.learner.weights()
        for s in self.samplers:
            s.set_weights(self.learner.version, weights)

    def evaluate(self, episodes: int | None = None) -> float:
        """Evaluation return of the current policy."""
        return self.learner.evaluate(episodes)

    def state(self) -> bytes:
        """Checkpoint bytes: the learner's state and the ``"sampling"`` section (see the module doc)."""
        return checkpoint_bytes(self.learner.state_tree() | {"sampling": self._sampling_state()})

    def _sampling_state(self) -> dict[str, Any]:
        """Everything besides the learner that the next updates depend on, or ``exact: False`` and the reason."""
        reason = "taken in the middle of an update" if self._busy or self.learner.pending_steps else ""
        try:
            samplers = [s.state() for s in self.samplers] if not reason else []
        except SnapshotError as exc:
            reason = str(exc)
        if reason:
            if not self._warned:
                log.warning("checkpoint cannot resume exactly (%s): a resumed run restores the learner only", reason)
                self._warned = True
            return {"exact": False, "reason": reason}
        return {"exact": True, "samplers": samplers, "next": self._next, "restarts": self.restarts,
                "torch_rng": torch.get_rng_state(), "episode_returns": list(self.learner.episode_returns),
                "admission": {"last_seq": dict(self.gate.last_seq), "rejected": dict(self.gate.rejected),
                              "admitted": self.gate.admitted},
                "wire": {"rejected": dict(self.decoder.rejected), "received": self.decoder.received}}

    def load_state(self, data: bytes) -> None:
        """Restore a checkpoint (the samplers too, where it holds their exact state) and rebroadcast."""
        ckpt = load_checkpoint(data)
        self.learner.load_state_tree(ckpt)
        sampling = ckpt.get("sampling")
        if sampling is None:
            reason = "the checkpoint holds no sampler state"
        elif not sampling["exact"]:
            reason = sampling["reason"]
        elif len(sampling["samplers"]) != len(self.samplers):
            reason = f"the checkpoint holds {len(sampling['samplers'])} samplers, this run has {len(self.samplers)}"
        else:
            reason = self._restore_sampling(sampling)
        if reason:
            log.warning("resume is not exact (%s): the learner is restored, the samplers start fresh episodes", reason)
        self.broadcast()

    def _restore_sampling(self, sampling: dict[str, Any]) -> str:
        """Restore the ``"sampling"`` section; on a mismatch rebuild fresh samplers and return the reason."""
        try:
            for sampler, state in zip(self.samplers, sampling["samplers"]):
                sampler.load_state(state)
        except (ValueError, KeyError) as exc:       # SnapshotError is a ValueError
            for i, sampler in enumerate(self.samplers):
                sampler.close()
                self.samplers[i] = Sampler(**self._sampler_kwargs[i])
            return f"sampler state does not fit this run: {exc}"
        self._next, self.restarts = int(sampling["next"]), int(sampling["restarts"])
        returns = self.learner.episode_returns
        self.learner.episode_returns = deque(sampling["episode_returns"], maxlen=returns.maxlen)
        gate, wire = sampling["admission"], sampling["wire"]
        self.gate.last_seq = {int(k): int(v) for k, v in gate["last_seq"].items()}
        self.gate.rejected, self.gate.admitted = Counter(gate["rejected"]), int(gate["admitted"])
        self.decoder.rejected, self.decoder.received = Counter(wire["rejected"]), int(wire["received"])
        torch.set_rng_state(sampling["torch_rng"])
        return ""

    def close(self) -> None:
        """Close the environments."""
        for s in self.samplers:
            s.close()
