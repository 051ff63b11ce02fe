"""The console's server with a hand-made hub: the token on every route (401 without it), the cookie, the
Origin check, the WebSocket's images and state, and the control endpoint's answers."""

import asyncio
import json
import struct

import pytest
from aiohttp import WSMsgType
from aiohttp.test_utils import TestClient, TestServer

from console import token as tokens
from console.server import image_message, make_app

TOKEN = "t" * 43


class Hub:
    fps = 15.0

    def __init__(self):
        self.viewers = 0
        self.image = (1, b"\xff\xd8jpeg-1", {"head": [1.0, 2.0]})
        self.commands = []
        self.sent = []

    def snapshot(self):
        return {"nodes": [{"name": "capture", "state": "up"}], "viewers": self.viewers}

    def latest_image(self):
        return self.image

    def image_sent(self, seq):
        self.sent.append(seq)

    def command(self, body):
        self.commands.append(body)
        return {"command": body.get("command"), "ok": True, "answer": "accepted"}


def run(test):
    async def main():
        hub = Hub()
        async with TestClient(TestServer(make_app(hub, TOKEN))) as client:
            await test(client, hub)

    asyncio.run(main())


ROUTES = [("GET", "/"), ("GET", "/static/console.js"), ("GET", "/frame.jpg"), ("GET", "/api/state"), ("GET", "/ws"),
          ("POST", "/api/control")]


@pytest.mark.parametrize("method,path", ROUTES)
def test_every_route_wants_the_token(method, path):
    async def test(client, hub):
        for kwargs in ({}, {"params": {"token": "wrong"}}, {"headers": {"Authorization": "Bearer wrong"}},
                       {"cookies": {tokens.COOKIE: "wrong"}}, {"params": {"token": TOKEN[:-1]}}):
            r = await client.request(method, path, **kwargs)
            assert r.status == 401, (path, kwargs)
            assert r.headers["WWW-Authenticate"].startswith("Bearer")
        assert hub.commands == []

    run(test)


def test_the_token_in_the_url_becomes_a_cookie():
    async def test(client, hub):
        r = await client.get("/", params={"token": TOKEN})
        assert r.status == 200 and "vfish console" in await r.text()
        morsel = r.cookies[tokens.COOKIE]
        assert morsel.value == TOKEN and morsel["httponly"] and morsel["samesite"] == "Strict"
        r = await client.get("/api/state")  # the client sends the cookie back
        assert r.status == 200 and (await r.json())["nodes"][0]["name"] == "capture"

    run(test)


def test_bearer_header_and_static_files():
    async def test(client, hub):
        auth = {"Authorization": f"Bearer {TOKEN}"}
        r = await client.get("/static/console.css", headers=auth)
        assert r.status == 200 and r.content_type == "text/css"
        r = await client.get("/static/secret.txt", headers=auth)
        assert r.status == 404
        r = await client.get("/static/..%2Fnode.py", headers=auth)
        assert r.status == 404
        r = await client.get("/frame.jpg", headers=auth)
        assert r.status == 200 and r.content_type == "image/jpeg" and await r.read() == b"\xff\xd8jpeg-1"

    run(test)


def test_control_posts_reach_the_hub_and_come_from_the_page_only():
    async def test(client, hub):
        auth = {"Authorization": f"Bearer {TOKEN}"}
        body = {"command": "mark", "args": {"label": "x"}}
        r = await client.post("/api/control", json=body, headers={**auth, "Origin": "http://evil.example"})
        assert r.status == 403 and hub.commands == []
        r = await client.post("/api/control", data="not json", headers=auth)
        assert r.status == 400 and (await r.json())["ok"] is False
        origin = f"http://{client.host}:{client.port}"
        r = await client.post("/api/control", json=body, headers={**auth, "Origin": origin})
        assert r.status == 200 and (await r.json()) == {"command": "mark", "ok": True, "answer": "accepted"}
        assert hub.commands == [body]

    run(test)


def test_websocket_pushes_new_images_and_the_state():
    async def test(client, hub):
        ws = await client.ws_connect("/ws", params={"token": TOKEN})
        got_image = got_state = None
        while got_image is None or got_state is None:
            msg = await asyncio.wait_for(ws.receive(), 5.0)
            if msg.type == WSMsgType.BINARY:
                got_image = msg.data
                hub.image = (2, b"\xff\xd8jpeg-2", None)
            elif msg.type == WSMsgType.TEXT:
                got_state = json.loads(msg.data)
        assert got_image == image_message(1, b"\xff\xd8jpeg-1", {"head": [1.0, 2.0]}) and got_state["viewers"] == 1
        n = struct.unpack("<I", got_image[:4])[0]
        assert json.loads(got_image[4:4 + n]) == {"seq": 1, "overlay": {"head": [1.0, 2.0]}}
        assert got_image[4 + n:] == b"\xff\xd8jpeg-1"
        # the new image waits until the page has drawn the last one and says so
        deadline = asyncio.get_running_loop().time() + 0.5
        while asyncio.get_running_loop().time() < deadline:
            try:
                msg = await asyncio.wait_for(ws.receive(), 0.1)
            except asyncio.TimeoutError:
                continue
            assert msg.type == WSMsgType.TEXT  # states only
        await ws.send_str("next")
        while True:  # then the next image is the new one, sent once
            msg = await asyncio.wait_for(ws.receive(), 5.0)
            if msg.type == WSMsgType.BINARY:
                assert msg.data.endswith(b"}\xff\xd8jpeg-2")
                break
        assert hub.sent == [1, 2]
        await ws.close()
        for _ in range(50):
            if hub.viewers == 0:
                break
            await asyncio.sleep(0.02)
        assert hub.viewers == 0

    run(test)


def test_websocket_from_another_origin_is_refused():
    async def test(client, hub):
        r = await client.get("/ws", params={"token": TOKEN}, headers={"Origin": "http://evil.example"})
        assert r.status == 403

    run(test)
