#!/usr/bin/env python3
"""Takes the screenshot of the live view in README.md and docs/live-view.md: headless Chromium, driven over the DevTools
protocol, on a page served by `beckon ... --serve ADDR --wait-for-viewer`, once the page has
drawn at least FRAMES frames. Needs `pip install websocket-client` and Debian's chromium.

    python3 scripts/screenshot_live_view.py http://127.0.0.1:8093/ docs/img/live-view.png 90
"""
import base64
import json
import re
import subprocess
import sys
import tempfile
import time

import websocket  # websocket-client

url, out, frames = sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 60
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

    target = call("Target.createTarget", {"url": "about:blank"})["targetId"]
    s = call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
    call("Emulation.setDeviceMetricsOverride", {"width": 1300, "height": 560, "deviceScaleFactor": 1, "mobile": False}, s)
    call("Page.navigate", {"url": url}, s)
    while True:
        r = call("Runtime.evaluate", {"expression": "JSON.stringify(window.beckonView ? window.beckonView.stats() : null)",
                                      "returnByValue": True}, s)
        stats = json.loads(r["result"]["value"])
        if stats and (stats["frames"] >= frames or stats["ended"]):
            break
        time.sleep(0.05)
    png = base64.b64decode(call("Page.captureScreenshot", {"format": "png"}, s)["data"])
    open(out, "wb").write(png)
    print(f"{out}: {len(png)} bytes, page {stats}")
finally:
    chrome.kill()
