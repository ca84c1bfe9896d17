#!/usr/bin/env python3
"""Takes the screenshots of Beckon's pages in README.md and docs/: headless Chromium, driven over
the DevTools protocol, on a page Beckon serves. Needs `pip install websocket-client` and Debian's
chromium.

The live view (served by `beckon ... --serve ADDR --wait-for-viewer`), once it has drawn FRAMES
frames:

    python3 scripts/screenshot_page.py live http://127.0.0.1:8093/?token=... docs/img/live-view.png 90

The labelling page (served by `beckon label --data DIR --suggest --model M --serve ADDR`): session
SESSION opened, FRAME shown, its first track chosen, then the page's KEYS pressed (e.g. `a`, accept
the track's suggestion), once the frame is drawn:

    python3 scripts/screenshot_page.py label http://127.0.0.1:8090/?token=... docs/img/label.jpg SESSION FRAME [KEYS]
"""
import base64
import json
import re
import subprocess
import sys
import tempfile
import time

import websocket  # websocket-client

page, url, out = sys.argv[1], sys.argv[2], sys.argv[3]
if page not in ("live", "label"):
    sys.exit(f"screenshot_page: the page is `live` or `label`, not {page!r}")
profile = tempfile.mkdtemp(prefix="beckon-shot-")
chrome = subprocess.Popen(
    ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--remote-debugging-port=0",
     "--remote-allow-origins=*", "--no-first-run", f"--user-data-dir={profile}", "about:blank"],
    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
try:
    for line in chrome.stderr:
        m = re.search(r"DevTools listening on (ws://\S+)", line)
        if m:
            break
    ws = websocket.create_connection(m.group(1), timeout=60)
    ids = iter(range(1, 10**9))

    def call(method, params=None, session=None):
        i = next(ids)
        msg = {"id": i, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        ws.send(json.dumps(msg))
        while True:
            r = json.loads(ws.recv())
            if r.get("id") == i:
                if "error" in r:
                    raise RuntimeError(f"{method}: {r['error']}")
                return r["result"]

    def js(expression):
        r = call("Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True}, s)
        return r["result"].get("value")

    def wait_for(expression, seconds=60):
        end = time.time() + seconds
        while time.time() < end:
            value = js(f"JSON.stringify({expression})")
            stats = json.loads(value) if value else None
            if stats and stats.get("ready"):
                return stats
            time.sleep(0.05)
        raise RuntimeError(f"the page was not ready in {seconds} s: {stats}")

    target = call("Target.createTarget", {"url": "about:blank"})["targetId"]
    s = call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
    width, height = (1300, 560) if page == "live" else (1300, 1010)
    call("Emulation.setDeviceMetricsOverride", {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}, s)
    call("Page.navigate", {"url": url}, s)
    if page == "live":
        frames = int(sys.argv[4]) if len(sys.argv) > 4 else 60
        stats = wait_for(f"(() => {{ const v = window.beckonView && window.beckonView.stats();"
                         f" return v && Object.assign(v, {{ready: v.frames >= {frames} || v.ended}}); }})()")
    else:
        session, frame, keys = sys.argv[4], int(sys.argv[5]), sys.argv[6] if len(sys.argv) > 6 else ""
        wait_for("(() => { const v = window.beckonLabel && window.beckonLabel.stats(); return v && {ready: v.sessions > 0}; })()")
        js(f"window.beckonLabel.open({json.dumps(session)})")
        wait_for(f"(() => {{ const v = window.beckonLabel.stats(); return Object.assign(v, {{ready: v.session === {json.dumps(session)}}}); }})()")
        # The player's own keys: G, the frame number, Enter; then ] chooses a track.
        key = "(k) => document.dispatchEvent(new KeyboardEvent('keydown', {key: k, bubbles: true}))"
        js(f"(() => {{ const el = document.getElementById('frameno'); el.value = {frame};"
           f" el.dispatchEvent(new KeyboardEvent('keydown', {{key: 'Enter', bubbles: true}})); ({key})(']');"
           f" for (const k of {json.dumps(keys)}) ({key})(k); }})()")
        stats = wait_for(f"(() => {{ const v = window.beckonLabel.stats();"
                         f" return Object.assign(v, {{ready: v.frame === {frame} && v.drawnFrame === {frame} && v.imageDrawn}}); }})()")
    # A page showing a camera's frame is a photograph: JPEG when OUT says so, a tenth the size.
    shot = {"format": "jpeg", "quality": 85} if out.endswith((".jpg", ".jpeg")) else {"format": "png"}
    data = base64.b64decode(call("Page.captureScreenshot", shot, s)["data"])
    open(out, "wb").write(data)
    print(f"{out}: {len(data)} bytes, page {stats}")
finally:
    chrome.kill()
