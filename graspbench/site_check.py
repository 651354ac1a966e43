"""Open pages of the static site in headless Chromium and report what a visitor would see go wrong.

Drives the system's Chromium (Debian's `chromium` package, `/usr/bin/chromium`) through Playwright's
DevTools client (`playwright` from PyPI, in the `test` extra; with `executable_path` it downloads no
browser of its own). Per page: console errors, uncaught script errors, requests that failed (a missing
image, script or stylesheet), images that did not decode (`naturalWidth == 0`), and links to local
files or anchors that do not exist, and tables wider than the window (a horizontal scrollbar: `overflowing`,
a table's id and its width beyond the space it has, in CSS px). Screenshots are saved where asked.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote, urlparse

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome")
LAUNCH_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
               "--disable-component-update", "--disable-sync"]


class BrowserUnavailable(RuntimeError):
    """No Chromium executable here (install Debian's `chromium`; `.ci/run` does)."""


def find_chromium() -> str | None:
    """The Chromium executable: `GRASPBENCH_CHROMIUM`, else the usual system paths, else `chromium` on PATH."""
    env = os.environ.get("GRASPBENCH_CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    for c in CHROMIUM_CANDIDATES:
        if Path(c).is_file():
            return c
    return shutil.which("chromium") or shutil.which("chromium-browser")


@dataclass
class PageReport:
    """What went wrong on one page (empty lists: nothing), and its screenshot if one was taken."""

    path: Path
    title: str = ""
    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    failed_requests: list[str] = field(default_factory=list)
    broken_images: list[str] = field(default_factory=list)
    broken_links: list[str] = field(default_factory=list)
    overflowing: list[str] = field(default_factory=list)
    images: int = 0
    links: int = 0
    screenshot: Path | None = None

    @property
    def problems(self) -> list[str]:
        return ([f"console error: {m}" for m in self.console_errors] + [f"script error: {m}" for m in self.page_errors]
                + [f"failed request: {m}" for m in self.failed_requests]
                + [f"broken image: {m}" for m in self.broken_images] + [f"broken link: {m}" for m in self.broken_links]
                + [f"wider than the window: {m}" for m in self.overflowing])

    @property
    def ok(self) -> bool:
        return not self.problems


_PAGE_FACTS = """() => ({
  images: Array.from(document.images).map(i => ({src: i.getAttribute('src'), ok: i.complete && i.naturalWidth > 0})),
  links: Array.from(document.querySelectorAll('a[href]')).map(a => a.href),
  ids: Array.from(document.querySelectorAll('[id]')).map(e => e.id),
  page_overflow: document.documentElement.scrollWidth - document.documentElement.clientWidth,
  overflowing: Array.from(document.querySelectorAll('table')).map(t => {
    const box = t.parentElement.classList.contains('wide') ? t.parentElement : t;
    return {id: t.id || '(a table without id)', over: Math.max(t.scrollWidth - box.clientWidth,
                                                               t.getBoundingClientRect().right - document.documentElement.clientWidth)};
  }).filter(o => o.over > 1),
})"""


def _link_problem(href: str, page: Path, ids_of) -> str | None:
    """Why a link is broken, or None. Local files must exist (and their #anchor too, for site pages);
    links leaving the file system are broken by definition (the site must work offline)."""
    u = urlparse(href)
    if u.scheme in ("data", "mailto", "javascript"):
        return None
    if u.scheme != "file":
        return f"{href} (not a local file: the site must work without a network)"
    target = Path(unquote(u.path))
    if not target.exists():
        return f"{href} (no such file)"
    if u.fragment and target.suffix == ".html" and u.fragment not in ids_of(target):
        return f"{href} (no element with id {u.fragment!r})"
    return None


def check_pages(pages: list[Path], *, screenshot_dir: Path | None = None, full_page: bool = False,
                viewport: tuple[int, int] = (1400, 900), timeout_s: float = 30.0,
                actions=None, image_type: str = "png", check_width: bool = True) -> list[PageReport]:
    """Open each page (a path to an .html file) in headless Chromium and report its problems.

    `screenshot_dir`: save `<stem>.png` (or `.jpg` with `image_type="jpeg"`, quality 70) per page there. `actions`: optional `callable(page, path)` run
    after load and before the checks (e.g. clicking a header), so its effects are checked too.
    `viewport`: the window (CSS px; 1,400 wide by default, the width the layout must fit); `check_width`:
    report tables (and the page) wider than it as problems."""
    from playwright.sync_api import sync_playwright

    exe = find_chromium()
    if exe is None:
        raise BrowserUnavailable("no Chromium found (tried GRASPBENCH_CHROMIUM, " + ", ".join(CHROMIUM_CANDIDATES)
                                 + ", PATH); on Debian/Ubuntu: apt-get install -y chromium")
    reports = []
    id_cache: dict[Path, set[str]] = {}
    # Playwright gives the browser a fresh, empty profile of its own (it refuses --user-data-dir).
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, headless=True,
                                     args=LAUNCH_ARGS)
        try:
            ctx = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})
            for path in pages:
                path = Path(path).resolve()
                rep = PageReport(path)
                page = ctx.new_page()
                page.on("console", lambda m, rep=rep: rep.console_errors.append(m.text) if m.type == "error" else None)
                page.on("pageerror", lambda e, rep=rep: rep.page_errors.append(str(e)))
                page.on("requestfailed", lambda r, rep=rep: rep.failed_requests.append(
                    f"{r.url} ({r.failure})"))
                page.goto(path.as_uri(), wait_until="load", timeout=timeout_s * 1000)
                if actions is not None:
                    actions(page, path)
                rep.title = page.title()
                facts = page.evaluate(_PAGE_FACTS)
                id_cache[path] = set(facts["ids"])
                rep.images, rep.links = len(facts["images"]), len(facts["links"])
                rep.broken_images = [i["src"] for i in facts["images"] if not i["ok"]]
                if check_width:
                    rep.overflowing = [f"table {o['id']} by {o['over']:.0f} px" for o in facts["overflowing"]]
                    if facts["page_overflow"] > 1 and not rep.overflowing:
                        rep.overflowing = [f"the page by {facts['page_overflow']:.0f} px"]

                def ids_of(target: Path, ctx=ctx) -> set[str]:
                    target = target.resolve()
                    if target not in id_cache:
                        p2 = ctx.new_page()
                        p2.goto(target.as_uri(), wait_until="load", timeout=timeout_s * 1000)
                        id_cache[target] = set(p2.evaluate(_PAGE_FACTS)["ids"])
                        p2.close()
                    return id_cache[target]

                for href in dict.fromkeys(facts["links"]):
                    why = _link_problem(href, path, ids_of)
                    if why:
                        rep.broken_links.append(why)
                if screenshot_dir is not None:
                    Path(screenshot_dir).mkdir(parents=True, exist_ok=True)
                    ext = "jpg" if image_type == "jpeg" else "png"
                    rep.screenshot = Path(screenshot_dir) / f"{path.stem}.{ext}"
                    extra = {"quality": 70} if image_type == "jpeg" else {}
                    page.screenshot(path=str(rep.screenshot), full_page=full_page, type=image_type, **extra)
                page.close()
                reports.append(rep)
        finally:
            browser.close()
    return reports


def method_page_for_screenshot(site) -> Path | None:
    """The method page the check opens: table1-quick's dcnn if there is one, else the first run's."""
    runs = sorted(site.runs, key=lambda r: (r.task != "table1-quick", r.method != "dcnn", r.task, r.method))
    return site.path.parent / runs[0].page if runs else None


def check_site(site, screenshot_dir: Path | None = None) -> list[PageReport]:
    """Check a built site (`graspbench.site.SiteResult`): its index (viewport screenshot, PNG) and one
    method page (full-page screenshot, JPEG), screenshots into `screenshot_dir` (default SITE/screenshots)."""
    out = Path(screenshot_dir) if screenshot_dir is not None else site.path.parent / "screenshots"
    reports = check_pages([site.path], screenshot_dir=out)
    page = method_page_for_screenshot(site)
    if page is not None:
        reports += check_pages([page], screenshot_dir=out, full_page=True, image_type="jpeg")
    return reports
