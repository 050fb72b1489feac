"""``/api/v1/recordings``: the MCAP files under the recordings directory (list and download)."""

from __future__ import annotations

import re
from typing import Any

from fastapi import APIRouter
from fastapi.responses import FileResponse

from app.api.deps import Ctx, ReadPrincipal
from app.api.errors import NotFound

router = APIRouter(prefix="/recordings", tags=["recordings"])
_NAME = re.compile(r"^[A-Za-z0-9_.\-]{1,128}\.mcap$")


@router.get("")
def list_recordings(ctx: Ctx, _who: ReadPrincipal) -> dict[str, Any]:
    directory = ctx.api.recordings_dir
    files = sorted(directory.glob("*.mcap")) if directory.is_dir() else []
    items = [
        {"name": p.name, "size_bytes": p.stat().st_size, "modified": p.stat().st_mtime}
        for p in files
        if p.is_file() and _NAME.match(p.name)
    ]
    return {"directory": str(directory), "recordings": items}


@router.get("/{name}")
def download(name: str, ctx: Ctx, _who: ReadPrincipal) -> FileResponse:
    directory = ctx.api.recordings_dir.resolve()
    path = (directory / name).resolve()
    if not _NAME.match(name) or path.parent != directory or not path.is_file():
        raise NotFound(f"no recording {name[:140]!r}")
    return FileResponse(path, media_type="application/octet-stream", filename=name)
