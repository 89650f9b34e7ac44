"""The ``api`` process: the FastAPI app served by uvicorn in a background thread, on the bus
through :class:`services.api.bus_bridge.BusBridge` (``humanav run api``).

``setup`` returns only once the HTTP server is listening (so the liveliness token means the
API answers); ``teardown`` stops uvicorn (open event streams get 1 s) and the build jobs.
"""

from __future__ import annotations

import sys
import threading
import time

from services.base import Service

SWITCH_INTERVAL_S = 0.0005


class ApiService(Service):
    name = "api"

    def setup(self) -> None:
        import uvicorn

        from services.api.app import create_app
        from services.api.bus_bridge import BusBridge
        from services.api.store import Store

        cfg = self.settings.api
        # the event loop answering the status shares the GIL with route plans (CPU-bound threads): it waits up to
        # one switch interval each time it needs the GIL back (default 5 ms, several times per request)
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        if cfg.token == "change-me":
            self.log.warning("api.token is the default 'change-me': set HUMANAV_API__TOKEN before exposing the API")
        self.store = Store(cfg.data_dir)
        self.bridge = BusBridge(self.bus, tuple(cfg.robots)).start()
        self.app = create_app(self.settings, self.bridge, store=self.store)
        self.app.state.ctx.start_warmup()  # background: the first destination does not build the planner
        config = uvicorn.Config(
            self.app, host=cfg.host, port=cfg.port, log_level="warning", access_log=False, lifespan="on",
            timeout_graceful_shutdown=1, loop="asyncio", http="h11",
        )  # fmt: skip
        self.server = uvicorn.Server(config)
        self._error: BaseException | None = None
        self._frozen = False

        def serve() -> None:
            try:
                self.server.run()
            except BaseException as exc:  # noqa: BLE001 - e.g. SystemExit when the port is taken
                self._error = exc

        self.thread = threading.Thread(target=serve, name="uvicorn", daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 30.0
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError(
                    f"the HTTP server did not start on {cfg.host}:{cfg.port} (port in use? set HUMANAV_API__PORT)"
                    + (f": {self._error!r}" if self._error else "")
                )
            time.sleep(0.02)
        self.log.info("HTTP API on http://%s:%d/ (data %s)", cfg.host, cfg.port, self.store.root)

    def tick(self, now: float) -> None:
        if not self._frozen and self.app.state.ctx.planner.done.is_set():
            # everything loaded so far (torch, the roadmap, the maps) out of the collector's way: a full
            # collection otherwise walks that whole heap while the event loop waits (the status tail)
            import gc

            gc.collect()
            gc.freeze()
            self._frozen = True
        if not self.thread.is_alive():
            self.state = "http-stopped"
            self.ctx.stop.set()

    tick_hz = 2.0

    def info(self) -> dict[str, str]:
        w = self.app.state.ctx.planner
        planner = "warming" if not w.done.is_set() else (f"failed: {w.report['error']}" if "error" in w.report else
                                                         f"ready {w.report.get('total_ms', 0):.0f} ms")  # fmt: skip
        return {"url": f"http://{self.settings.api.host}:{self.settings.api.port}/", "data_dir": str(self.store.root),
                "planner": planner}  # fmt: skip

    def teardown(self) -> None:
        self.server.should_exit = True
        self.thread.join(5.0)
        if self.thread.is_alive():
            self.server.force_exit = True
            self.thread.join(2.0)
        self.app.state.ctx.close()
        self.bridge.close()
        self.store.close()
