"""The notebooks as a website (`./dev site`), checked in a real browser: headless Chromium
(Debian's `chromium` and `chromium-driver`, which ./dev installs as root) driven by selenium.

The site is built here, into a temporary folder, by the same function as `./dev site`, and
served over HTTP on localhost. Every page must load with no severe console message (a
script or a resource that failed, such as anything asked of the network, which the test
machine does not have) and every image on it must decode; on the lesson page, moving a
slider of the kernel-free sliders must change the picture.
"""

import base64
import functools
import http.server
import importlib.util
import shutil
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver") or (
    "/usr/bin/chromedriver" if Path("/usr/bin/chromedriver").is_file() else None)
NO_BROWSER = (
    "selenium is not installed (./dev setup)" if importlib.util.find_spec("selenium") is None
    else "no chromium here (as root: apt-get install chromium chromium-driver; ./dev does it)"
    if CHROMIUM is None
    else "no chromedriver here (as root: apt-get install chromium-driver; ./dev does it)"
    if CHROMEDRIVER is None else None)

pytestmark = pytest.mark.skipif(NO_BROWSER is not None, reason=f"no browser: {NO_BROWSER}")


def load_site_builder():
    spec = importlib.util.spec_from_file_location("fitkoch_site", ROOT / "tools" / "site.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The built site, served on localhost: (its folder, base URL, the pages' file names with
    the notebooks first)."""
    folder = tmp_path_factory.mktemp("site")
    pages = load_site_builder().build(folder)

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Quiet, directory=folder))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield folder, f"http://127.0.0.1:{server.server_address[1]}/", [p.name for p in pages]
    server.shutdown()
    server.server_close()


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """Headless Chromium started here, listening for DevTools on 127.0.0.1, and chromedriver
    attached to it there. Everything is reached by address, not by the name `localhost`
    (which selenium and chromedriver would use, and which a machine without /etc/hosts, such
    as a minimal Debian chroot, cannot resolve)."""
    import subprocess
    import time

    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common import utils

    class LoopbackService(Service):
        @property
        def service_url(self) -> str:
            return f"http://127.0.0.1:{self.port}"

        def is_connectable(self) -> bool:
            return utils.is_connectable(self.port, host="127.0.0.1")

    devtools = _free_port()
    chromium = subprocess.Popen(
        [CHROMIUM, "--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu",
         "--window-size=1280,1000", "--no-first-run", "--disable-background-networking",
         f"--remote-debugging-port={devtools}", "--remote-debugging-address=127.0.0.1",
         f"--user-data-dir={tmp_path_factory.mktemp('chromium')}", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not utils.is_connectable(devtools, host="127.0.0.1"):
            if chromium.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"chromium did not open its DevTools port (exit {chromium.poll()})")
            time.sleep(0.2)
        options = webdriver.ChromeOptions()
        options.debugger_address = f"127.0.0.1:{devtools}"
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        # the driver named explicitly: selenium-manager (which would download one) never runs
        driver = webdriver.Chrome(service=LoopbackService(executable_path=CHROMEDRIVER),
                                  options=options)
        driver.set_page_load_timeout(60)
        driver.set_script_timeout(30)
        yield driver
        driver.quit()
    finally:
        chromium.terminate()
        try:
            chromium.wait(timeout=20)
        except subprocess.TimeoutExpired:
            chromium.kill()


def open_page(browser, url):
    """Load `url`; the severe console messages it logged."""
    browser.get_log("browser")                       # forget the previous page's messages
    browser.get(url)
    browser.execute_async_script(
        "const done = arguments[0];"
        "if (document.readyState === 'complete') done(); else addEventListener('load', () => done());")
    return [entry["message"] for entry in browser.get_log("browser") if entry["level"] == "SEVERE"]


def image_widths(browser):
    """Every <img> on the page decoded: its natural width, 0 where it does not decode."""
    return browser.execute_async_script(
        "const done = arguments[0];"
        "Promise.all([...document.images].map(i => i.decode().then(() => i.naturalWidth, () => 0)))"
        ".then(done);")


def test_every_page_loads_and_its_images_decode(site, browser):
    folder, base, pages = site
    assert pages[0] == "00_lesson.html"                 # the lesson first
    every = sorted(p.name for p in folder.glob("*.html"))
    assert set(every) == set(pages) | {"404.html"}      # no page left out of the list below
    images = {}
    for page in every:
        errors = open_page(browser, base + page)
        widths = images[page] = image_widths(browser)
        assert not errors, f"{page}: console errors {errors}"
        assert all(w > 0 for w in widths), f"{page}: images that do not decode: {widths}"
    # each notebook page shows the figures of its kept outputs; the front page and README theirs
    assert all(len(images[p]) >= 3 for p in pages if p[:2].isdigit())
    assert len(images["index.html"]) >= 2 and len(images["readme.html"]) >= 2   # curtain, skirt


def test_pages_link_to_each_other(site, browser):
    _, base, pages = site
    for page in ("index.html", "00_lesson.html"):
        open_page(browser, base + page)
        hrefs = {a.split("#")[0].rsplit("/", 1)[-1]
                 for a in browser.execute_script("return [...document.links].map(a => a.href)")}
        assert set(pages) <= hrefs, f"{page} does not link to {set(pages) - hrefs}"


def test_every_link_within_the_site_finds_its_page_and_section(site):
    """Every `<a href>` from one page of the site to another (or to itself) names a file
    that is there and, with a `#section`, an element of that id on it: a notebook's link to
    `00_lesson.ipynb` had led nowhere on the site, and headings with code in them had
    table-of-contents links to ids their headings did not have. (The 404 page's links are
    the server's root's, `/...`, and not checked.)"""
    import html.parser
    import posixpath
    from urllib.parse import unquote, urlsplit

    folder, _, _ = site

    class Page(html.parser.HTMLParser):
        def __init__(self):
            super().__init__()
            self.links, self.ids = [], set()

        def handle_starttag(self, tag, attrs):
            attrs = dict(attrs)
            if attrs.get("id"):
                self.ids.add(attrs["id"])
            if tag == "a" and attrs.get("href"):
                self.links.append(attrs["href"])

    pages = {}
    for path in folder.rglob("*.html"):
        page = pages[path.relative_to(folder).as_posix()] = Page()
        page.feed(path.read_text(encoding="utf-8"))
    broken, checked = [], 0
    for name, page in pages.items():
        if name == "404.html":
            continue
        for href in page.links:
            parts = urlsplit(href)
            if parts.scheme or parts.netloc or href.startswith(("/", "mailto:")):
                continue
            target = (posixpath.normpath(posixpath.join(posixpath.dirname(name),
                                                        unquote(parts.path)))
                      if parts.path else name)
            checked += 1
            if not (folder / target).exists():
                broken.append(f"{name}: {href} (no {target})")
            elif parts.fragment and target in pages and unquote(parts.fragment) not in \
                    pages[target].ids:
                broken.append(f"{name}: {href} (no id {parts.fragment!r} on {target})")
    assert checked > 100 and not broken, "\n".join(broken)


def test_a_lesson_slider_changes_the_figure(site, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    _, base, _ = site
    assert not open_page(browser, base + "00_lesson.html")
    sliders = browser.find_elements(By.CSS_SELECTOR, "#fk-sweeps input[type=range]")
    assert {s.get_attribute("data-knob") for s in sliders} >= {"n", "h", "e1"}
    slider = next(s for s in sliders if s.get_attribute("data-knob") == "h")
    picture = browser.find_element(By.CSS_SELECTOR, "#fk-sweeps img[data-knob=h]")
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", picture)
    before, start = picture.screenshot_as_png, slider.get_attribute("value")
    slider.send_keys(Keys.RIGHT, Keys.RIGHT)            # as a reader moves it, from the keyboard
    assert slider.get_attribute("value") != start
    after = picture.screenshot_as_png
    assert before != after, "the figure did not change when the slider moved"
    assert not [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    # the picture shown is one of the precomputed frames, not a broken one
    assert browser.execute_script("return arguments[0].naturalWidth", picture) > 0
    assert base64.b64decode(picture.get_attribute("src").split(",", 1)[1])[:4] == b"\x89PNG"
