"""Serial backend: every actor's logic in this process, no Ray; fragments still cross the wire codec."""
from __future__ import annotations

import logging
import time
from typing import Any

from distirl.rl.admission import AdmissionGate, FragmentSpec, rejection_counters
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
        self.gate = AdmissionGate(spec)
        self.stall_timeout_s = stall_timeout_s
        self.restarts = 0
        self._next = 0
        self.broadcast()

    def train_step(self) -> dict[str, Any]:
        """Sample until a batch is ready, then update; a RuntimeError when nothing is admitted for
        ``stall_timeout_s``."""
        deadline = time.monotonic() + self.stall_timeout_s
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
                self.samplers[i] = Sampler(**dict(self._sampler_kwargs[i], fail_at_step=-1))
                self.samplers[i].set_weights(self.learner.version, self.learner.weights())
                self.restarts += 1
                continue
            received = self.decoder.accept(encode(fragment_message(fragment)))
            if received is not None and self.gate.admit(received, self.learner.version):
                self.learner.add(received)
                deadline = time.monotonic() + self.stall_timeout_s
        metrics = self.learner.update()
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
        """Checkpoint bytes."""
        return self.learner.state()

    def load_state(self, data: bytes) -> None:
        """Restore a checkpoint and rebroadcast."""
        self.learner.load_state(data)
        self.broadcast()

    def close(self) -> None:
        """Close the environments."""
        for s in self.samplers:
            s.close()
