"""Every asset the viewer pages load, found the way a browser finds them: the pages' `src`/`href` attributes and
import map, then each module's static `import ... from '...'` / `import '...'`, recursively. Used by the viewer
tests on the TestClient and on a clean install's `diffopt serve`."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from urllib.parse import urljoin

Fetch = Callable[[str], tuple[int, str, str]]
"""GET a path: (status, content type, text)."""

_ATTR = re.compile(r"""\b(?:src|href)="([^"#]+)\"""")
_IMPORT_MAP = re.compile(r'<script type="importmap">(.*?)</script>', re.S)
_IMPORT = re.compile(r"""^\s*(?:import|export)\s[^;]*?\bfrom\s*['"]([^'"]+)['"]|^\s*import\s*['"]([^'"]+)['"]""",
                     re.M)


def _resolve(spec: str, base: str, imports: dict[str, str]) -> str:
    if spec.startswith(("./", "../", "/")):
        return urljoin(base, spec)
    if spec in imports:
        return imports[spec]
    prefix = max((k for k in imports if k.endswith("/") and spec.startswith(k)), key=len, default=None)
    if prefix is None:
        raise AssertionError(f"{base} imports {spec!r}, which the import map does not name")
    return imports[prefix] + spec[len(prefix):]


def crawl(fetch: Fetch, pages: list[str]) -> dict[str, tuple[int, str]]:
    """{path: (status, content type)} of the pages and of everything they load."""
    seen: dict[str, tuple[int, str]] = {}
    todo: list[tuple[str, dict[str, str]]] = []
    for page in pages:
        status, ctype, html = fetch(page)
        seen[page] = (status, ctype)
        match = _IMPORT_MAP.search(html)
        imports = json.loads(match.group(1))["imports"] if match else {}
        links = [urljoin(page, u) for u in _ATTR.findall(html) if not u.startswith("data:")]
        todo += [(u, imports) for u in [*links, *imports.values()] if not u.endswith("/")]
    while todo:
        url, imports = todo.pop()
        if url in seen:
            continue
        status, ctype, text = fetch(url)
        seen[url] = (status, ctype)
        if status == 200 and url.endswith(".js"):
            for a, b in _IMPORT.findall(text):
                todo.append((_resolve(a or b, url, imports), imports))
    return seen
