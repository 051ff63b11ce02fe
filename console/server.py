"""The console's web server (aiohttp): the static page, its WebSocket and the control endpoint.

Routes, every one behind the token (:mod:`console.token`; 401 without it):

- ``GET /`` the page; ``GET /static/NAME`` its CSS and JavaScript (from ``console/static``);
- ``GET /ws`` a WebSocket on which the server pushes the newest camera image (a binary message: the
  JPEG and what is drawn over it) at up to ``[console] fps``, each once the page has drawn the last
  (it sends ``next``) and the state (a text message, JSON: :meth:`console.state.ConsoleState.snapshot`)
  four times a second; a slow page gets fewer images, never a queue;
- ``GET /frame.jpg`` the newest camera image (grey, nothing drawn on it); ``GET /api/state`` the state as JSON;
- ``POST /api/control`` ``{"command", "args"}``: one of the known commands (:mod:`console.commands`),
  answered with ``{"ok", "answer"}``.

A token given as ``?token=`` is kept in a cookie (HttpOnly, SameSite=Strict), so the page's own requests
carry it. Requests that change something (the control POST, the WebSocket) must come from the page
itself: an ``Origin`` other than the server's is refused (403).

An image on the WebSocket is one binary message: a 4-byte little-endian length, that many bytes of
JSON (``seq``, ``overlay``: :func:`console.draw.overlay`), then the JPEG.

The server gets its data from a *hub* (:class:`console.node.ConsoleNode`), with ``snapshot()``,
``latest_image()`` → ``(seq, jpeg or None, overlay)``, ``image_sent(seq)`` (a page took that image: the
hub makes the next one), ``viewers`` (pages open; the hub makes images only while one is), ``fps`` and
``command(body)`` → answer dict (blocking: run in a worker thread).
"""

from __future__ import annotations

import asyncio
import json
import struct
import weakref
from importlib import resources
from urllib.parse import urlsplit

from aiohttp import WSCloseCode, WSMsgType, web

from console import token as tokens

STATE_INTERVAL_S = 0.25
HUB = web.AppKey("hub", object)
PAGES = web.AppKey("pages", weakref.WeakSet)
_STATIC = {"console.css": "text/css", "console.js": "application/javascript", "index.html": "text/html"}


def _static_bytes(name: str) -> bytes:
    return resources.files("console").joinpath("static", name).read_bytes()


def make_app(hub, token: str) -> web.Application:
    """The aiohttp application serving ``hub`` behind ``token``."""

    @web.middleware
    async def auth(request, handler):
        given = tokens.supplied(request.query, request.cookies, request.headers)
        if not tokens.matches(given, token):
            return web.Response(status=401, text="401: this page needs its token (the URL vfish printed, ?token=...)\n",
                                headers={"WWW-Authenticate": 'Bearer realm="vfish console"'})
        origin = request.headers.get("Origin")
        if origin and (request.method != "GET" or request.path == "/ws"):
            if urlsplit(origin).netloc != request.host:
                return web.Response(status=403, text="403: requests must come from the console's own page\n")
        response = await handler(request)
        if request.query.get("token") and isinstance(response, web.Response):
            response.set_cookie(tokens.COOKIE, given, httponly=True, samesite="Strict", path="/")
        return response

    app = web.Application(middlewares=[auth], client_max_size=64 * 1024)
    app[HUB] = hub
    app[PAGES] = weakref.WeakSet()
    app.on_shutdown.append(_close_pages)
    app.router.add_get("/", index)
    app.router.add_get("/static/{name}", static)
    app.router.add_get("/ws", websocket)
    app.router.add_get("/frame.jpg", frame_jpeg)
    app.router.add_get("/api/state", state)
    app.router.add_post("/api/control", control)
    return app


async def index(request):
    return web.Response(body=_static_bytes("index.html"), content_type="text/html", headers={"Cache-Control": "no-store"})


async def static(request):
    name = request.match_info["name"]
    if name not in _STATIC:
        raise web.HTTPNotFound()
    return web.Response(body=_static_bytes(name), content_type=_STATIC[name], headers={"Cache-Control": "no-store"})


async def frame_jpeg(request):
    hub = request.app[HUB]
    hub.viewers += 1  # a request for the image counts as a page open until the image is there
    try:
        seq, jpeg, _ = hub.latest_image()
        waited = 0.0
        while jpeg is None and waited < 2.0:
            await asyncio.sleep(0.05)
            waited += 0.05
            seq, jpeg, _ = hub.latest_image()
    finally:
        hub.viewers -= 1
    if jpeg is None:
        return web.Response(status=503, text="503: no camera image yet\n")
    hub.image_sent(seq)
    return web.Response(body=jpeg, content_type="image/jpeg", headers={"Cache-Control": "no-store", "X-Image-Seq": str(seq)})


async def state(request):
    return web.json_response(request.app[HUB].snapshot())


async def control(request):
    try:
        body = await request.json()
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError):
        return web.json_response({"ok": False, "answer": "expected a JSON object {command, args}"}, status=400)
    hub = request.app[HUB]
    answer = await asyncio.get_running_loop().run_in_executor(None, hub.command, body)
    return web.json_response(answer, status=200 if answer.get("sent", True) else 400)


async def websocket(request):
    hub = request.app[HUB]
    ws = web.WebSocketResponse(heartbeat=30.0, max_msg_size=64 * 1024)  # a starved browser may pong late
    await ws.prepare(request)
    request.app[PAGES].add(ws)
    hub.viewers += 1
    drawn = asyncio.Event()  # the page has drawn the last image sent (it says "next")
    drawn.set()
    sender = asyncio.create_task(_push(ws, hub, drawn))
    try:
        async for msg in ws:
            if msg.type == WSMsgType.TEXT and msg.data == "next":
                drawn.set()
            elif msg.type == WSMsgType.ERROR:
                break
    finally:
        hub.viewers -= 1
        sender.cancel()
        try:
            await sender
        except (asyncio.CancelledError, ConnectionError):
            pass
    return ws


def image_message(seq: int, jpeg: bytes, shapes) -> bytes:
    """One image for the WebSocket: length of the JSON header (4 bytes, little-endian), the header, the JPEG."""
    header = json.dumps({"seq": seq, "overlay": shapes}, separators=(",", ":")).encode("utf-8")
    return struct.pack("<I", len(header)) + header + jpeg


async def _close_pages(app) -> None:
    """On shutdown: close every page's WebSocket (going away), so the server stops at once."""
    for ws in list(app[PAGES]):
        await ws.close(code=WSCloseCode.GOING_AWAY, message=b"the console stopped")


async def _push(ws, hub, drawn: asyncio.Event) -> None:
    """Send the newest image at up to ``hub.fps``, each once the page has drawn the one before
    (``drawn``), and the state every :data:`STATE_INTERVAL_S`. A page that draws slowly gets fewer
    images, and the hub makes no more than the pages take (:meth:`hub.image_sent`)."""
    loop = asyncio.get_running_loop()
    period = 1.0 / hub.fps
    last_seq, last_state = -1, 0.0
    next_at = loop.time()
    while not ws.closed:
        seq, jpeg, shapes = hub.latest_image()
        if jpeg is not None and seq != last_seq and drawn.is_set():
            last_seq = seq
            drawn.clear()
            await ws.send_bytes(image_message(seq, jpeg, shapes))
            hub.image_sent(seq)
        now = loop.time()
        if now - last_state >= STATE_INTERVAL_S:
            last_state = now
            await ws.send_str(json.dumps(hub.snapshot()))
        # checked at twice the image rate, so a new image waits at most half a period
        next_at = max(next_at + period / 2, loop.time())
        await asyncio.sleep(next_at - loop.time())
