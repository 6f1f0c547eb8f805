"""What the learner publishes: weights, progress (credit), the Stop, its metrics, and its liveliness."""
from __future__ import annotations

import math
import os
import socket
import time

import zenoh

from zenrl.protocol import (
    Metrics,
    Progress,
    RunKeys,
    Stop,
    Weights,
    encode_metrics,
    encode_progress,
    encode_stop,
    encode_weights,
    spans,
)
from zenrl.protocol.credit import CreditLedger
from zenrl.protocol.session import metrics_publisher, reliable_publisher


class Outbox:
    """The learner's publishers, and its liveliness token (by which actors notice a new learner)::

        outbox = Outbox(session, keys, run_id)
        outbox.weights(version, env_steps, policy)   # a new version
        outbox.progress(version, env_steps, credit)  # what was received and consumed, per actor
        outbox.resend_weights()                      # the heartbeat, for late joiners and lost samples
        outbox.stop("done")
    """

    def __init__(self, session: zenoh.Session, keys: RunKeys, run_id: str):
        self.run_id = run_id
        self.weights_pub = reliable_publisher(session, keys.weights)
        self.progress_pub = reliable_publisher(session, keys.progress)
        self.control_pub = reliable_publisher(session, keys.control)
        self.metrics_pub = metrics_publisher(session, keys.metrics("learner", "0"))
        self.alive_token = session.liveliness().declare_token(keys.alive("learner", "0"))
        self.encoded_weights = b""  # the newest weights, as sent
        self.host, self.pid = socket.gethostname(), os.getpid()

    def weights(self, version: int, env_steps: int, policy) -> None:
        with spans.span("weights encode"):
            arrays = {k: v.detach().cpu().numpy() for k, v in policy.state_dict().items()}
            self.encoded_weights = encode_weights(Weights(self.run_id, version, env_steps, arrays))
        self.resend_weights()

    def resend_weights(self) -> None:
        with spans.span("broadcast"):
            self.weights_pub.put(self.encoded_weights)

    def progress(self, version: int, env_steps: int, credit: CreditLedger) -> None:
        with spans.span("broadcast"):
            self.progress_pub.put(encode_progress(Progress(self.run_id, version, env_steps, dict(credit.consumed),
                                                           dict(credit.received))))

    def stop(self, reason: str) -> None:
        self.control_pub.put(encode_stop(Stop(self.run_id, reason)))

    def metrics(self, values: dict[str, float], row: str = "") -> None:
        """The learner's live metrics (``row`` ""), or a metrics.csv row of kind ``row``."""
        self.metrics_pub.put(encode_metrics(Metrics(self.run_id, "learner", "0", self.host, self.pid, time.time(),
                                                    values, row)))

    def row(self, row: dict) -> None:
        """A metrics.csv row as a metrics message: its kind, and its finite numbers (an update whose every
        gradient step was skipped has no losses to send)."""
        self.metrics({name: value for name, value in row.items() if name != "kind" and value is not None
                      and math.isfinite(value)}, row["kind"])
