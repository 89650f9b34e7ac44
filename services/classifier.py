"""classifier: live windows → confidences (ε_L, ε_R, ε_S) and latent z.

Subscribes ``window`` (PathWindow) and publishes one ``confidence`` message per window,
carrying the window's odometry sequence number and stamp. The queryable ``classify``
answers batch requests (ClassifyRequest → ClassifyReply). Torch runs with
``classifier.torch_threads`` threads (default 1) so the control loop never starves; a
single window goes through the model's numpy fast path.
"""

from __future__ import annotations

import time

import numpy as np
import zenoh

from services.base import Service
from shared.bus.messages import ClassifyReply, ClassifyRequest, Confidence, DecodeError, PathWindow, decode, encode
from shared.guidance.confidence import window_confidence


class ClassifierService(Service):
    name = "classifier"

    def setup(self) -> None:
        from shared.behaviour.classifier import load_model

        s = self.settings.classifier
        self.model = load_model(s.model, threads=s.torch_threads)
        self.model_id = str(self.model.meta.get("name") or self.model.meta.get("_dir", s.model))
        self.seq = 0
        self.pub = self.bus.publisher(self.keys.confidence, Confidence)
        self.bus.subscribe(self.keys.window, PathWindow, self.on_window)
        self.bus.queryable(self.keys.classify, self.on_query)
        self.log.info("model %s (n=%d, labels %s)", self.model_id, self.model.n, self.model.label_protocol)

    def on_window(self, w: PathWindow) -> None:
        if time.time() - w.stamp_s > self.settings.controller.confidence_timeout_s:
            self.counters.inc("stale.window")  # e.g. a backlog after SIGSTOP/SIGCONT: useless to the controller
            return
        if w.n != self.model.n:
            self.counters.inc("rejected.window.n")
            return
        self.pub.put(
            window_confidence(self.model, np.asarray(w.features, dtype=np.float32).reshape(5, w.n),
                              robot_id=self.keys.robot_id, seq=self.seq, window_seq=w.seq, x_m=w.x_m, y_m=w.y_m,
                              s_m=w.s_m, odom_seq=w.odom_seq, odom_stamp_s=w.odom_stamp_s)
        )  # fmt: skip
        self.seq += 1

    def on_query(self, query: zenoh.Query) -> None:
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            req = decode(payload, ClassifyRequest)
            if req.robot_id != self.keys.robot_id:  # like every subscription (Bus.subscribe check_robot)
                raise DecodeError("ClassifyRequest", f"robot_id {req.robot_id!r} is not {self.keys.robot_id!r}")
            if req.n != self.model.n:
                raise DecodeError("ClassifyRequest", f"n={req.n}, model expects n={self.model.n}")
            if req.windows:
                w = np.asarray(req.windows, dtype=np.float32).reshape(len(req.windows), 5, req.n)
                probs, lat = self.model.classify(w)
            else:
                probs, lat = np.zeros((0, 3)), np.zeros((0, self.model.latent))
            reply = ClassifyReply(robot_id=self.keys.robot_id, probabilities=probs.astype(float).tolist(),
                                  latents=lat.astype(float).tolist(), model=self.model_id)  # fmt: skip
            self.counters.inc("received.classify")
        except DecodeError as exc:
            self.counters.inc("rejected.classify")
            reply = ClassifyReply(robot_id=self.keys.robot_id, probabilities=[], latents=[], model=self.model_id,
                                  error=exc.reason[:500])  # fmt: skip
        except Exception as exc:  # noqa: BLE001
            self.counters.inc("errors.classify")
            reply = ClassifyReply(robot_id=self.keys.robot_id, probabilities=[], latents=[], model=self.model_id,
                                  error=f"{type(exc).__name__}: {exc}"[:500])  # fmt: skip
        query.reply(self.keys.classify, encode(reply))

    def info(self) -> dict[str, str]:
        return {"model": self.model_id, "n": str(self.model.n)}
