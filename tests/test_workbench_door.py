"""The workbench's door (`web_panels.http_gate`), on a real viser server on loopback.

With a token, nothing is served without it — neither the page nor the websocket — and a browser
that opens `/?token=…` once gets a cookie and a working workbench. Without a token, only this
server's own loopback names are answered and websockets only from its own origin (DNS rebinding).
"""

from __future__ import annotations

import http.client
from collections.abc import Iterator
from pathlib import Path

import pytest
import viser
from browser_helpers import chromium, free_port, open_workbench
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect as ws_connect

from server.serve import start_workbench

TOKEN = "workbench-door-token-0123"
VISER = [f"viser-v{viser.__version__}"]  # the subprotocol viser's own client offers


@pytest.fixture(scope="module")
def benches(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, object]]:
    tmp = tmp_path_factory.mktemp("door")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DUET_USER_PRESETS", str(tmp / "user_presets"))
        locked = start_workbench("disc_single", port=free_port(), out_root=tmp / "a", token=TOKEN)
        open_ = start_workbench("disc_single", port=free_port(), out_root=tmp / "b")
        try:
            yield {"locked": locked[0], "open": open_[0]}
        finally:
            for wb, live in (locked, open_):
                wb.close()
                live.close()


def _get(port: int, path: str = "/", headers: dict[str, str] | None = None):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        c.request("GET", path, headers={"Host": f"127.0.0.1:{port}", **(headers or {})})
        r = c.getresponse()
        return r.status, dict(r.getheaders()), r.read()
    finally:
        c.close()


def _port(wb) -> int:
    return int(wb.server.get_port())


def test_with_a_token_no_page_and_no_websocket_without_it(benches) -> None:
    port = _port(benches["locked"])
    status, _, body = _get(port)
    assert status == 401 and b"token" in body
    assert _get(port, "/", {"Cookie": "duet_token=wrong-token-wrong-token"})[0] == 401
    with pytest.raises(InvalidStatus) as denied:
        ws_connect(f"ws://127.0.0.1:{port}/", open_timeout=5).close()
    assert denied.value.response.status_code == 401


def test_the_token_in_the_url_becomes_an_httponly_cookie(benches) -> None:
    port = _port(benches["locked"])
    status, headers, _ = _get(port, f"/?token={TOKEN}")
    assert status == 303 and headers["Location"] == "/"  # the token leaves the address bar
    cookie = headers["Set-Cookie"]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    value = cookie.split(";")[0]
    assert _get(port, "/", {"Cookie": value})[0] == 200
    assert _get(port, "/", {"Authorization": f"Bearer {TOKEN}"})[0] == 200
    with ws_connect(
        f"ws://127.0.0.1:{port}/",
        additional_headers={"Cookie": value},
        subprotocols=VISER,
        open_timeout=5,
    ) as ws:
        assert ws.protocol.state.name == "OPEN"


def test_without_a_token_only_this_servers_names_and_origin(benches) -> None:
    port = _port(benches["open"])
    assert _get(port)[0] == 200
    assert _get(port, "/", {"Host": f"localhost:{port}"})[0] == 200
    assert _get(port, "/", {"Host": f"attacker.test:{port}"})[0] == 403
    with pytest.raises(InvalidStatus) as denied:
        ws_connect(f"ws://127.0.0.1:{port}/", origin="http://attacker.test", open_timeout=5)
    assert denied.value.response.status_code == 403
    with ws_connect(
        f"ws://127.0.0.1:{port}/",
        origin=f"http://127.0.0.1:{port}",
        subprotocols=VISER,
        open_timeout=5,
    ) as ws:
        assert ws.protocol.state.name == "OPEN"


def test_clients_beyond_the_limit_get_503(benches) -> None:
    from web_panels.http_gate import MAX_CLIENTS

    port = _port(benches["open"])
    url, proto = f"ws://127.0.0.1:{port}/", VISER
    open_ = [ws_connect(url, subprotocols=proto, open_timeout=5) for _ in range(MAX_CLIENTS)]
    try:
        with pytest.raises(InvalidStatus) as denied:
            ws_connect(url, subprotocols=proto, open_timeout=5)
        assert denied.value.response.status_code == 503
    finally:
        for ws in open_:
            ws.close()
    with ws_connect(url, subprotocols=proto, open_timeout=5) as ws:  # room again
        assert ws.protocol.state.name == "OPEN"


@pytest.mark.browser
def test_a_browser_gets_in_with_the_token_and_not_without(benches, tmp_path: Path) -> None:
    url = benches["locked"].url.replace("0.0.0.0", "127.0.0.1")
    with chromium(tmp_path / "profile") as ctx:
        page = ctx.new_page()
        page.goto(url)
        assert "needs its token" in page.inner_text("body")
        assert page.locator("canvas").count() == 0
        page.close()
        page = open_workbench(ctx, f"{url}/?token={TOKEN}")  # the GUI arrives over the websocket
        assert "token" not in page.url
        page.close()
