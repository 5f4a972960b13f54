"""Open a `madr report` page in headless Chromium, check that every figure rendered, and take a screenshot.

Needs Debian's Chromium (`apt-get install chromium`: /usr/bin/chromium) and the Playwright driver
(`pip install playwright==1.66.0`; its own browser download is not used). Exit 1 when an image failed to
decode or render (naturalWidth 0), the page asked for anything over the network, or the page is blank.

    python benchmarks/report_screenshot.py RUN/report.html [--out report.png] [--chromium /usr/bin/chromium]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report")
    ap.add_argument("--out", default="report.png")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    page_url = Path(args.report).resolve().as_uri()
    requests: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=args.chromium, args=FLAGS)
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        page.on("request", lambda r: requests.append(r.url))
        page.goto(page_url, wait_until="load")
        images = page.evaluate("""() => Array.from(document.images).map(i => ({alt: i.alt, complete: i.complete,
                                   width: i.naturalWidth, height: i.naturalHeight}))""")
        sections = page.evaluate("() => Array.from(document.querySelectorAll('h2')).map(h => h.textContent)")
        height = page.evaluate("() => document.body.scrollHeight")
        page.screenshot(path=args.out, full_page=True)
        browser.close()
    external = [u for u in requests if not (u.startswith("file:") or u.startswith("data:"))]
    bad = [i for i in images if not i["complete"] or i["width"] == 0]
    print(json.dumps({"report": args.report, "sections": sections, "images": len(images),
                      "images_not_rendered": bad, "external_requests": external, "page_height_px": height,
                      "screenshot": args.out}, indent=2))
    return 1 if bad or external or not images or height < 500 else 0


if __name__ == "__main__":
    sys.exit(main())
