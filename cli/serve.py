"""`aermani-place serve`: the operator console and REST API (FastAPI + uvicorn, viser beside it)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

def register(sub) -> None:
    p = sub.add_parser("serve", help="run the operator console and REST API",
                       description="The web console (open the printed URL) and the REST API under /api/v1 "
                                   "(OpenAPI at /docs). --demo: a generated scene library, the simulated vehicle, "
                                   "Click mode and replay; Ctrl-C stops everything it started.")
    p.add_argument("--host", default=None, help="interface to bind (default 127.0.0.1; anything else needs care: "
                                                "set a token and a firewall)")
    p.add_argument("--port", type=int, default=None, help="HTTP port (default 8000)")
    p.add_argument("--data", type=Path, default=None, help="data folder: database, job artefacts (default build/console)")
    p.add_argument("--scenes", type=Path, default=None, help="scene library folder (default DATA/scenes)")
    p.add_argument("--vehicle", default=None, help="MAVLink URL to connect at start, e.g. udpin://0.0.0.0:14540 "
                                                   "(default: none, plans only)")
    p.add_argument("--vehicle-profile", type=Path, default=None, metavar="FILE",
                   help="the vehicle profile (TOML, or a shipped one by name: sim, px4-sitl): fence, frame, pose source, "
                        "tolerance... Without one a real vehicle plans but does not fly; --demo uses sim")
    p.add_argument("--demo", action="store_true", help="demo scene library + the simulated vehicle as a child process")
    p.add_argument("--no-view3d", action="store_true", help="do not start the viser 3D view")
    p.add_argument("--view3d-port", type=int, default=None, help="port of the 3D view (default: a free one)")
    p.add_argument("--camera-recording", type=Path, default=None, metavar="PATH",
                   help="play a recording as the camera (ROS 1 .bag, ROS 2 bag folder / .db3, .mcap, TUM folder): "
                        "the page scrubs it by time and Capture stores its frame with the recording's own pose")
    p.add_argument("--camera-intrinsics", type=Path, default=None, metavar="FILE",
                   help="the recording's intrinsics JSON (fx, fy, cx, cy, width, height[, depth_scale]): a TUM folder "
                        "needs it; it overrides a bag's colour CameraInfo")
    p.add_argument("--abort-action", choices=["hold", "climb"], default=None, help="what Abort does in flight (default hold)")
    p.add_argument("--log-level", default="warning")
    p.set_defaults(func=_serve)


def _serve(args) -> int:
    import logging
    import os
    # The API thread waits for the GIL behind the CPU threads (ground..plan) for up to the switch
    # interval per hand-over; 1 ms instead of 5 keeps GET /jobs/{id} quick while jobs compute.
    sys.setswitchinterval(float(os.environ.get("AERMANI_SERVE_GIL_SWITCH_S", "0.001")))

    import uvicorn

    from server.app import create_app
    from server.settings import ServerSettings

    settings = ServerSettings(**_overrides(args))
    if settings.vehicle_profile is not None:
        from vehicle.profile import ProfileError, load_profile, resolve_path
        try:   # refused before anything starts, naming the field
            settings.vehicle_profile = resolve_path(settings.vehicle_profile)
            load_profile(settings.vehicle_profile)
        except ProfileError as e:
            print(f"serve: {e.message}", file=sys.stderr)
            return 2
    if settings.camera_recording is not None:
        refusal = _recording_refusal(settings)
        if refusal:
            print(f"serve: {refusal}", file=sys.stderr)
            return 2
    token_configured = settings.token is not None and bool(settings.token.get_secret_value())
    token = settings.ensure_token()
    read_token = settings.ensure_read_token()
    if not settings.loopback:
        msg = ("binding beyond loopback: reads need a token too, but traffic is plain HTTP - put a TLS reverse "
               "proxy in front (docs/api.md, Security)")
        if not token_configured:
            msg += "; the token was generated, not configured (set AERMANI_SERVE_TOKEN)"
        print(f"WARNING: {msg}", file=sys.stderr)
    logging.basicConfig(level=getattr(logging, args.log_level.upper(), logging.WARNING),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    app = create_app(settings)
    console = app.state.console
    shown = "localhost" if settings.host in ("127.0.0.1", "0.0.0.0") else settings.host

    def announce() -> None:
        frag = f"#token={token}" if not token_configured else ""
        print(f"AERMANI-PLACE console: http://{shown}:{settings.port}/{frag}", flush=True)
        if token_configured:
            print("  token: from AERMANI_SERVE_TOKEN (send it as 'Authorization: Bearer <token>')", flush=True)
        if settings.reads_protected:
            print(f"  reads need a token here; a watcher's URL: http://{shown}:{settings.port}/#read={read_token}", flush=True)
        view = "in the page (through /view3d/, ticketed)" if console.view_url() else "off"
        print(f"  API: http://{shown}:{settings.port}/docs    3D view: {view}", flush=True)
        if console.sim is not None:
            print(f"  simulated vehicle: {console.sim.url} (child process {console.sim.proc.pid})", flush=True)
            if console.sim.camera_port is not None:
                print(f"  its camera: 127.0.0.1:{console.sim.camera_port} (the page's camera panel: Capture)", flush=True)
        elif settings.vehicle_url:
            print(f"  vehicle: {settings.vehicle_url} ({'connected' if console.vehicle.connected else 'NOT connected: retrying'})",
                  flush=True)
        else:
            print("  vehicle: none (plans only; connect one from the page or POST /api/v1/vehicle/connect)", flush=True)
        if settings.camera_recording is not None:
            cam = console.camera
            print(f"  camera: recording {cam.path} ({cam.recording.kind}, {cam.duration_s:.2f} s; the page's "
                  "camera panel scrubs it)", flush=True)
        prof = console.vehicle.profile
        print(f"  vehicle profile: {prof.name} ({prof.source})" if prof is not None else
              "  vehicle profile: none (a real vehicle plans but does not fly: --vehicle-profile FILE)", flush=True)
        print("  Ctrl-C stops the console and everything it started.", flush=True)

    console.announce = announce
    # ws_max_size: the 3D view's relay is the only WebSocket; what a browser sends it is small (its
    # own limit is 64 kB), so a huge frame is refused before it is buffered whole
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level=args.log_level, access_log=False,
                            lifespan="on", timeout_graceful_shutdown=5, ws_max_size=1024 * 1024)
    server = uvicorn.Server(config)
    try:
        server.run()
    except KeyboardInterrupt:
        pass
    return 0 if server.started else 1


def _overrides(args) -> dict:
    """The flags given, as ServerSettings fields (unset flags leave the environment's values)."""
    overrides = {k: v for k, v in {"host": args.host, "port": args.port, "data_dir": args.data, "scenes_dir": args.scenes,
                                   "vehicle_url": args.vehicle, "view3d_port": args.view3d_port,
                                   "abort_action": args.abort_action, "vehicle_profile": args.vehicle_profile,
                                   "camera_recording": args.camera_recording,
                                   "camera_intrinsics": args.camera_intrinsics}.items()
                 if v is not None}
    if args.demo:
        overrides["demo"] = True
    if args.no_view3d:
        overrides["view3d"] = False
    return overrides


def _recording_refusal(settings) -> str | None:
    """Why --camera-recording cannot be played (opened once here, so a bad one stops the start)."""
    from vehicle.camera.recorded import open_recording
    from vehicle.camera.recorded.errors import RecordingError
    try:
        open_recording(settings.camera_recording, intrinsics=settings.camera_intrinsics).close()
    except RecordingError as e:
        return f"--camera-recording {settings.camera_recording}: {e}"
    return None
