"""`aermani-place mcp`: the console's placements as MCP tools for an agent (aermani_client/mcp_server.py)."""
from __future__ import annotations

import os
import sys


def register(sub) -> None:
    p = sub.add_parser("mcp", help="serve the console's placements as Model Context Protocol tools for an agent",
                       description="An MCP server (stdio or streamable HTTP) over a running console: scenes, capture, "
                                   "placements, plans, override, abort, the vehicle; the operator confirms in the page "
                                   "(request_confirmation waits for them).")
    p.add_argument("--console", default=os.environ.get("AERMANI_CONSOLE_URL", "http://127.0.0.1:8000"),
                   help="the console's URL (the printed one with #token=... works; default http://127.0.0.1:8000)")
    p.add_argument("--token", default=None, help="the console's bearer token (default: AERMANI_SERVE_TOKEN, or the "
                                                 "URL's #token=)")
    p.add_argument("--transport", choices=["stdio", "http"], default="stdio")
    p.add_argument("--host", default="127.0.0.1", help="--transport http: interface (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8765, help="--transport http: port (default 8765; path /mcp)")
    p.add_argument("--http-token", default=os.environ.get("AERMANI_MCP_TOKEN"),
                   help="--transport http: the bearer token the agent must send (default AERMANI_MCP_TOKEN; "
                        "generated and printed when unset)")
    p.add_argument("--agent-name", default="MCP agent", help="who asks the operator, as the page shows it")
    p.add_argument("--confirm-timeout", type=float, default=300.0, metavar="S",
                   help="request_confirmation's default wait for the operator (default 300 s)")
    p.add_argument("--allow-agent-confirm", action="store_true",
                   help="add confirm_placement (flies without the operator); refused unless the console's vehicle "
                        "is the simulated one")
    p.set_defaults(func=_mcp)


def check_agent_confirm(console: str, token: str | None) -> str | None:
    """None when agent confirm may be offered, else why not (the console's vehicle must be simulated)."""
    from aermani_client import Client, ClientError
    from aermani_client.mcp_server import AGENT_CONFIRM_REFUSED
    try:
        with Client(console, token=token, timeout_s=10) as c:
            v = c.vehicle()
    except ClientError as e:
        return AGENT_CONFIRM_REFUSED.format(why=f"the console did not say what its vehicle is ({e})")
    if not v.simulated:
        what = f"the vehicle at {v.url}" if v.connected else "no vehicle is connected"
        return AGENT_CONFIRM_REFUSED.format(why=f"{what}, not the simulated one")
    return None


def _mcp(args) -> int:
    import logging

    from aermani_client.mcp_server import build_server, serve_http
    logging.getLogger("httpx").setLevel(logging.WARNING)   # a line per request would drown the agent's log
    if args.allow_agent_confirm:
        why = check_agent_confirm(args.console, args.token)
        if why is not None:
            print(f"aermani-place mcp: refused to start: {why}", file=sys.stderr)
            return 2
        print("aermani-place mcp: --allow-agent-confirm: confirm_placement flies the SIMULATED vehicle without "
              "the operator", file=sys.stderr)
    server = build_server(args.console, args.token, args.allow_agent_confirm, args.agent_name, args.confirm_timeout)
    if args.transport == "stdio":
        server.run("stdio")     # stdout is the protocol: everything else goes to stderr
    else:
        import secrets
        token = args.http_token or secrets.token_urlsafe(24)
        shown = "" if args.http_token else f" (send 'Authorization: Bearer {token}')"
        print(f"aermani-place mcp: streamable HTTP on http://{args.host}:{args.port}/mcp{shown}", file=sys.stderr,
              flush=True)
        serve_http(server, args.host, args.port, token)
    return 0
