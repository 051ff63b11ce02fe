"""The console in a real browser: `vfish sim --console` as a user starts it, the page in headless chromium.

The camera image changes between two reads, the node panels show rates near the configured ones,
clicking a behaviour switch changes the animator's figure in `vfish status`, and a request without the
token or with a wrong one gets 401. With ``VFISH_CONSOLE_SHOTS=DIR`` the page's screenshots go there.
"""

import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from console.browser import Browser, chromium_paths
from tests.rig.support import wait_for

pytest.importorskip("selenium")
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(None in chromium_paths(), reason="needs chromium and chromium-driver (scripts/bootstrap.sh)")]

FPS = 40.0
REFRESH_HZ = 30.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """`vfish sim --console` running until the module's tests are done: (config file, page URL, port)."""
    tmp = tmp_path_factory.mktemp("console_rig")
    port = free_port()
    cfg = tmp / "rig.toml"
    cfg.write_text(f'[rig]\nruntime_dir = "{tmp / "run"}"\nstate_dir = "{tmp / "state"}"\n'
                   f'[console]\nport = {port}\n[display]\nrefresh_hz = {REFRESH_HZ}\n')
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--config", str(cfg), "--fps", str(FPS), "--size", "640x512",
                             "--display-size", "320x180", "--console", "--quiet"], cwd=tmp, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONPATH": str(Path.cwd())})
    lines = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    try:
        assert wait_for(lambda: any("vfish: console: http" in line for line in lines) or proc.poll() is not None, 90, 0.1), "".join(lines)
        url = next((line.split("vfish: console: ", 1)[1].strip() for line in lines if "vfish: console: http" in line), None)
        assert url is not None, "".join(lines)
        yield cfg, url, port
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def page(rig):
    cfg, url, port = rig
    browser = Browser()
    try:
        browser.driver.get(url)
        yield browser.driver
    finally:
        browser.close()


def shot(driver, name):
    folder = os.environ.get("VFISH_CONSOLE_SHOTS")
    if folder:
        Path(folder).mkdir(parents=True, exist_ok=True)
        driver.save_screenshot(str(Path(folder) / f"{name}.png"))


# the camera image as the page shows it (its canvas): size, a sum over its pixels, the images drawn so
# far, and how many pixels have the head ring's red and the contour's green
IMAGE_SUM = """
const c = document.getElementById('camera');
if (!c.dataset.images) return null;
const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
let s = 0, red = 0, green = 0;
for (let i = 0; i < d.length; i += 4) {
  s += d[i] * 3 + d[i + 1] * 5 + d[i + 2] * 7;
  if (d[i] > 200 && d[i + 1] < 100 && d[i + 2] < 100) red += 1;
  if (d[i + 1] > 160 && d[i] < 120 && d[i + 2] < 120) green += 1;
}
return [c.width, c.height, s, c.dataset.images, red, green];
"""


# the answers the page lists, read at once (the page redraws the list with every state)
ANSWERS = "return [...document.querySelectorAll('#answers li')].map((li) => [li.textContent, li.className]);"


def test_the_camera_image_changes(page):
    first = []
    assert wait_for(lambda: first.append(page.execute_script(IMAGE_SUM)) or first[-1] is not None, 30, 0.2)
    width, height, total, count, _, _ = first[-1]
    assert (width, height) == (640, 512)  # the frame at [console] width_px (640): not scaled
    later = []
    assert wait_for(lambda: later.append(page.execute_script(IMAGE_SUM)) or (later[-1][2] != total and later[-1][3] != count), 10, 0.2), later[-1]
    # the tracked fish is drawn over it: the head ring and the pose's contour (the sim fish is found in
    # nearly every frame)
    assert wait_for(lambda: later.append(page.execute_script(IMAGE_SUM)) or (later[-1][4] > 20 and later[-1][5] > 40), 10, 0.2), later[-1]
    shot(page, "camera")


# the page's own drawOverlay on a black canvas of its own: the brightest pixel near each probe point
DRAW_HAND_BUILT = """
const [shapes, probes] = arguments;
const c = document.createElement('canvas'); c.width = 200; c.height = 120;
const g = c.getContext('2d'); g.fillStyle = 'black'; g.fillRect(0, 0, 200, 120);
drawOverlay(g, shapes);
return probes.map(([x, y]) => {
  let best = [0, 0, 0];
  const d = g.getImageData(x - 1, y - 1, 3, 3).data;
  for (let i = 0; i < d.length; i += 4) if (d[i] + d[i + 1] + d[i + 2] > best[0] + best[1] + best[2]) best = [d[i], d[i + 1], d[i + 2]];
  return best;
});
"""

# the legend's colours (console.js COLOURS), as directions: antialiasing over black scales them
LEGEND = {"contour": (80, 220, 80), "midline": (255, 230, 0), "bones": (230, 60, 255), "head": (255, 40, 40), "zone": (0, 200, 255)}


def test_the_page_draws_a_hand_built_pose_contour_midline_bones_head_and_zones(page):
    """The overlay of a hand-built pose (console/draw.py's shapes) drawn by the page itself: each shape
    in its legend colour where it lies, and nothing elsewhere."""
    shapes = {"contour": [[20, 20], [180, 20], [180, 100], [20, 100]], "midline": [[40, 50], [160, 50]],
              "joints": [[40, 80], [100, 80], [160, 80]], "head": [30, 35],
              "zones": [{"name": "left", "points": [[5, 5], [60, 5], [60, 15], [5, 15]]}]}
    probes = {"contour": (100, 20), "midline": (100, 50), "bones": (70, 80), "head": (35, 35), "zone": (45, 15), "nothing": (100, 110)}
    got = dict(zip(probes, page.execute_script(DRAW_HAND_BUILT, shapes, list(probes.values()))))
    assert got.pop("nothing") == [0, 0, 0]

    def nearest(rgb):
        top = max(rgb)
        assert top >= 100, rgb  # drawn there (antialiased at worst to about half)
        return min(LEGEND, key=lambda k: sum((a / top - b / max(LEGEND[k])) ** 2 for a, b in zip(rgb, LEGEND[k])))

    assert {name: nearest(rgb) for name, rgb in got.items()} == {name: name for name in got}


def test_node_panels_show_rates_near_the_configured_ones(page):
    def rate(name):
        found = page.find_elements("css selector", f'.node[data-name="{name}"]')
        text = found[0].get_attribute("data-rate") if found else ""
        return float(text) if text else None

    expected = {"capture": FPS, "tracker": FPS, "animator": FPS}

    def near():
        rates = {name: rate(name) for name in expected}
        return all(r is not None and abs(r - want) <= 0.2 * want for (name, want), r in zip(expected.items(), rates.values()))

    assert wait_for(near, 40, 0.5), {name: rate(name) for name in expected}
    displays = page.find_elements("css selector", '.node[data-name^="display"]')
    assert displays and displays[0].get_attribute("data-state") == "up"
    shot(page, "nodes")


def test_a_behaviour_switch_reaches_the_animator(page, rig):
    cfg, url, port = rig

    def behaviour_in_status():
        out = subprocess.run([sys.executable, "-m", "rig.cli", "status", "--config", str(cfg), "--once", "--wait", "1.5"],
                             capture_output=True, text=True, timeout=120).stdout
        return out

    assert "behaviour.main=approach" not in behaviour_in_status()
    button = []
    assert wait_for(lambda: button.extend(page.find_elements("id", "behaviour-main-approach")) or button, 20, 0.2)
    button[0].click()
    answers = []
    assert wait_for(lambda: answers.extend(text for text, cls in page.execute_script(ANSWERS) if cls == "ok") or
                    any(a.startswith("behaviour:") for a in answers), 20, 0.2), answers
    status = []
    assert wait_for(lambda: status.append(behaviour_in_status()) or "behaviour.main=approach" in status[-1], 40, 0.2), status[-1]
    # the page shows it too: the display's switch is marked current
    assert wait_for(lambda: "current" in page.find_element("id", "behaviour-main-approach").get_attribute("class"), 10, 0.2)
    shot(page, "behaviour")


@pytest.mark.parametrize("path", ["/", "/api/state", "/frame.jpg", "/ws", "/static/console.js"])
@pytest.mark.parametrize("token", [None, "wrong", "bearer-wrong"])
def test_without_the_token_401(rig, path, token):
    cfg, url, port = rig
    address = f"http://127.0.0.1:{port}{path}"
    headers = {}
    if token == "wrong":
        address += "?token=wrong"
    elif token == "bearer-wrong":
        headers["Authorization"] = "Bearer " + url.rsplit("=", 1)[1][:-1]  # one character short
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(urllib.request.Request(address, headers=headers), timeout=10)
    assert err.value.code == 401


def test_with_the_token_200(rig):
    cfg, url, port = rig
    token = url.rsplit("=", 1)[1]
    with urllib.request.urlopen(urllib.request.Request(f"http://127.0.0.1:{port}/api/state",
                                                       headers={"Authorization": f"Bearer {token}"}), timeout=10) as r:
        assert r.status == 200


def test_mark_by_key_and_record_show_the_nodes_answers(page):
    from selenium.webdriver.common.action_chains import ActionChains

    label = page.find_element("id", "mark-label")
    label.clear()
    label.send_keys("fish at the glass")  # an "m" typed here is text, not a mark
    page.execute_script("document.activeElement.blur()")
    ActionChains(page).send_keys("m").perform()  # the key, outside the input: a mark with the label
    answers = []

    def answered(prefix):
        answers[:] = page.execute_script(ANSWERS)
        return any(text.startswith(prefix) and cls in ("ok", "refused") and "sending" not in text for text, cls in answers)

    assert wait_for(lambda: answered("mark: accepted by capture"), 30, 0.2), answers
    page.find_element("id", "record-stop").click()  # no recording in this run: the capture node says so
    assert wait_for(lambda: answered("record: "), 30, 0.2), answers
    assert sum(text.startswith("mark:") for text, _ in answers) == 1
    shot(page, "controls")
