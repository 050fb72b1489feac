"""The session history page: the trainee's own progress first, no empty plots, the glossary in a fold."""

from __future__ import annotations

import re
import secrets
from pathlib import Path

import httpx

from app.api.records import RecordsDB
from app.api.settings import TokenGrant
from app.services.settings import Settings
from tests.api.conftest import api_settings, serve

T0 = 1_800_000_000.0  # UNIX [s]


def _attempts(db: RecordsDB) -> None:
    """alice: three attempts (grasped in 30 s, 12 s, 20 s; two clear stitches), bob: one, never grasped."""
    for k, (grasp_s, clear) in enumerate(((30.0, False), (12.0, True), (20.0, True))):
        start = T0 + 100.0 * k
        attempt = db.start(trainee="alice", scenario="sh26-port", gains=None, now=start)
        db.update(
            attempt.id,
            status="completed",
            grasped_at=start + grasp_s,
            time_to_grasp_s=grasp_s,
            stitch_success=True,
            joint_limit_hit=not clear,
        )
    db.start(trainee="bob", scenario="sh26-port", gains=None, now=T0 + 1000.0)


def _cells(text: str, table_class: str) -> list[list[str]]:
    table = re.search(rf'<table class="{table_class}">(.*?)</table>', text, re.S)
    assert table is not None
    return [re.findall(r"<td>(.*?)</td>", row) for row in re.findall(r"<tr>(.*?)</tr>", table.group(1), re.S)[1:]]


def test_the_trainee_sees_their_progress_first_and_the_supervisor_everyones(bus_endpoint: str, tmp_path: Path) -> None:
    tokens = {
        secrets.token_urlsafe(32): TokenGrant(role="trainee", user="alice"),
        secrets.token_urlsafe(32): TokenGrant(role="trainee", user="carol"),
        secrets.token_urlsafe(32): TokenGrant(role="supervisor", user="sam"),
    }
    api = api_settings(tmp_path, tokens=tokens)
    db = RecordsDB(api.database_path)
    _attempts(db)
    db.close()
    token_of = {grant.user: token for token, grant in tokens.items()}
    with serve(Settings(connect=bus_endpoint), api) as door:
        pages = {
            user: httpx.get(f"{door.url}/sessions", headers={"Authorization": f"Bearer {token}"}, timeout=30.0).text
            for user, token in token_of.items()
        }
    alice, carol, sam = pages["alice"], pages["carol"], pages["sam"]
    assert alice.index("Your progress") < alice.index("Every attempt")
    assert _cells(alice, "progress") == [["alice", "3", "3", "2", "30.0", "20.0", "12.0"]]
    assert '<img src="/api/v1/sessions/learning-curve.png?trainee=alice"' in alice
    assert "No attempts yet" in carol and "<img" not in carol  # nothing to plot: no empty plots
    assert sam.index("Progress per trainee") < sam.index("Every attempt")
    assert _cells(sam, "progress") == [
        ["alice", "3", "3", "2", "30.0", "20.0", "12.0"],
        ["bob", "1", "0", "0", "", "", ""],
    ]
    assert '<img src="/api/v1/sessions/learning-curve.png"' in sam
    for page in (alice, sam):
        assert '<details class="glossary"><summary>What the columns mean</summary>' in page
