"""aermani_client: a typed Python client for the AERMANI-PLACE console's REST API (sync and async),
and the MCP tool server built on it (`aermani-place mcp`, aermani_client/mcp_server.py)."""
from .client import AsyncClient, Client, Event
from .errors import ApiProblem, ClientError, ConsoleUnreachable, WaitTimeout
from .models import Job, JobState, Problem, SceneDetail, SceneInfo, VehicleStatusOut

__all__ = ["ApiProblem", "AsyncClient", "Client", "ClientError", "ConsoleUnreachable", "Event", "Job", "JobState",
           "Problem", "SceneDetail", "SceneInfo", "VehicleStatusOut", "WaitTimeout"]
