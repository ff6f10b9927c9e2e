"""Open HTML reports (`avp report --html`) in headless Chromium and fail on what a reader would see go wrong.

    python tests/browser/check_reports.py --screenshots results/browser/screenshots REPORT.html…

`make test-browser` runs it (it is no pytest module: `make test` does not collect it). For each report:
no console error, uncaught exception or failed load; no request but the file itself and its data: URIs (it
works offline); every interactive figure drawn (``window.avpReport`` resolves to the number of figure
specs and each has its SVG); every image decoded; the Table I table present; hovering a point of the first
two interactive figures shows its trial, and a click on a legend entry hides that trace (a second shows it).
It writes a PNG of each section (``<two folders above>-<section>.png``), of the top of the page and of each
hover. First it checks itself: a page with a console error, a missing image and an exception must be
reported as failing, so that a pass means something. Exit 0 when every report passes, 1 otherwise (each
failure printed).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from chromium import BrowserError, Chromium, Page  # noqa: E402

BROKEN = """<!DOCTYPE html><html><head><meta charset="utf-8"><title>broken</title></head><body>
<img src="missing.png" alt="missing"><script>console.error("deliberate"); undefinedFunction();</script>
</body></html>"""

STATE = """(async () => {
  let drawn = null, failure = null;
  try { drawn = window.avpReport ? await window.avpReport : 0; } catch (e) { failure = String(e); }
  const specs = [...document.querySelectorAll("script[data-avp-figure]")].map(s => s.dataset.avpFigure);
  const undrawn = specs.filter(id => {
    const el = document.getElementById(id);
    return !el || el.dataset.drawn !== "true" || !el.querySelector("svg.main-svg");
  });
  const images = [...document.images];
  const broken = images.filter(i => !i.complete || i.naturalWidth === 0).map(i => i.alt || i.src.slice(0, 40));
  const sections = [...document.querySelectorAll("main > section")].map(s => s.id);
  return {drawn, failure, specs: specs.length, figures: specs, undrawn, images: images.length, broken, sections,
          table1: !!document.getElementById("table-table1"), title: document.title};
})()"""


def problems(page: Page, state: dict) -> list[str]:
    """What is wrong with a loaded report page (empty when it passes)."""
    found = list(page.errors)
    remote = [u for u in page.requests[1:] if not u.startswith("data:")]
    found += [f"requested {u} (the report must need nothing but itself)" for u in remote]
    if state["failure"]:
        found.append(f"the figures failed: {state['failure']}")
    if state["drawn"] != state["specs"]:
        found.append(f"{state['drawn']} of {state['specs']} interactive figures drawn")
    found += [f"figure {f} not drawn" for f in state["undrawn"]]
    found += [f"image {i} not shown" for i in state["broken"]]
    if not state["table1"]:
        found.append("no Table I (table-table1)")
    return found


def interact(page: Page, figure: str, screenshots: Path | None, stem: str) -> list[str]:
    """Hover the first point of an interactive figure (its label must name a trial or a swept value) and click
    its first legend entry (the trace must be hidden, then shown again by a second click)."""
    found = []
    x, y = page.centre_of(f"#{figure} .scatterlayer .trace .points path")
    page.mouse("mouseMoved", x, y)
    label = page.evaluate(
        f"new Promise(r => setTimeout(() => r(document.querySelector('#{figure} .hoverlayer')?.textContent"
        " || ''), 400))"
    )
    if not any(word in label for word in ("trial", "trials")):
        found.append(f"hovering a point of {figure} shows no trial (label {label!r})")
    elif screenshots is not None:
        print(f"  hover on {figure}: {label[:100]!r}")
        page.screenshot(screenshots / f"{stem}-hover-{figure}.png", selector=f"#{figure}", in_view=True)
    visible = f"document.getElementById('{figure}')._fullData[0].visible"
    for want in ("legendonly", True):
        x, y = page.centre_of(f"#{figure} .legend .traces .legendtoggle")
        page.mouse("click", x, y)
        got = page.evaluate(f"new Promise(r => setTimeout(() => r({visible}), 800))")  # after the double-click wait
        if got != want:
            found.append(f"clicking the legend of {figure}: the first trace is {got!r}, not {want!r}")
            break
    return found


def check(browser: Chromium, report: Path, screenshots: Path | None) -> list[str]:
    page = browser.open(report)
    state = page.evaluate(STATE)
    found = problems(page, state)
    stem = "-".join(report.resolve().parent.parts[-2:])  # results/browser/sweep/report.html: browser-sweep
    if not found:
        for figure in state["figures"][:2]:
            found += interact(page, figure, screenshots, stem)
        found += [e for e in page.errors if e not in found]
    print(
        f"{report}: {state['title']!r}: {state['drawn']}/{state['specs']} interactive figures drawn, "
        f"{state['images']} images, sections {', '.join(state['sections'])}"
    )
    if screenshots is not None:
        page.evaluate("window.scrollTo(0, 0)")
        shots = [page.screenshot(screenshots / f"{stem}-top.png", max_height=1400)]
        for section in state["sections"]:
            shots.append(page.screenshot(screenshots / f"{stem}-{section}.png", selector=f"#{section}"))
        for s in shots:
            print(f"  wrote {s}")
    return found


def self_check(browser: Chromium) -> None:
    """The checks must fail a broken page: a console error, an exception and a missing image."""
    with tempfile.TemporaryDirectory() as tmp:
        page_path = Path(tmp) / "broken.html"
        page_path.write_text(BROKEN)
        page = browser.open(page_path)
        found = problems(page, page.evaluate(STATE))
    wanted = ("console.error: deliberate", "undefinedFunction", "image missing not shown", "no Table I")
    missed = [w for w in wanted if not any(w in f for f in found)]
    if missed:
        raise SystemExit(f"the browser check does not see {missed} on a broken page (it saw {found})")
    print(f"self-check: a broken page fails with {len(found)} problems, as it should")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reports", nargs="+", type=Path, help="report.html files to open")
    parser.add_argument("--screenshots", type=Path, help="directory for the PNG screenshots")
    args = parser.parse_args(argv)
    failed = 0
    try:
        with Chromium() as browser:
            self_check(browser)
            for report in args.reports:
                if not report.is_file():
                    print(f"FAIL {report}: no such file")
                    failed += 1
                    continue
                found = check(browser, report, args.screenshots)
                for f in found:
                    print(f"FAIL {report}: {f}")
                failed += bool(found)
    except BrowserError as exc:
        print(f"FAIL: {exc}")
        return 1
    print(f"{len(args.reports) - failed} of {len(args.reports)} reports pass in headless Chromium")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
