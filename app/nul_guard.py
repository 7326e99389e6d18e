"""Reject NUL characters (U+0000) in the path and the query before any route or database sees them: PostgreSQL
cannot store them in text and answered every such request with a 500. A 400 problem names the field."""

from __future__ import annotations

from urllib.parse import parse_qsl, unquote

from starlette.types import Receive, Scope, Send

from app.asgi import HttpMiddleware
from app.problems import Problem, problem_response

NUL = "\x00"


class NulByte(Problem):
    status, slug, title = 400, "nul-byte", "NUL character in the request"


def nul_field(path: str, query: bytes) -> str | None:
    """"path" or "query parameter 'x'" when it holds a NUL (after percent-decoding), else None."""
    if NUL in path or NUL in unquote(path):
        return "path"
    for name, value in parse_qsl(query.decode("latin-1"), keep_blank_values=True):
        if NUL in name or NUL in value:
            return f"query parameter {name.replace(NUL, '')!r}"
    return None


class NulGuardMiddleware(HttpMiddleware):
    async def handle(self, scope: Scope, receive: Receive, send: Send) -> None:
        field = nul_field(scope.get("path", ""), scope.get("query_string", b""))
        if field is None:
            await self.app(scope, receive, send)
            return
        problem = NulByte(f"the {field} contains a NUL character (U+0000); no request value may contain one",
                          field=field, limit="no U+0000 characters")
        await problem_response(problem, scope["path"].replace(NUL, "")[:200])(scope, receive, send)
