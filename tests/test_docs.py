"""The documentation site: it builds with warnings as errors, every tutorial runs as written,
the generated references say exactly what the FMUs and the command line say, its links
resolve, and a real headless browser renders its navigation and figures."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

# One xdist worker runs this whole module (--dist loadgroup): its module fixture starts the
# site build and every tutorial once, two at a time, for all of its tests.
pytestmark = pytest.mark.xdist_group("docs")

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
TUTORIALS = sorted(p for p in (DOCS / "tutorials").glob("*.md") if p.name != "index.md")
VENV_BIN = Path(sys.executable).parent
HELP_COLUMNS = "100"  # the width the CLI reference is generated at
BLOCK_TIMEOUT = 240  # s for one block of a tutorial
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@dataclass(frozen=True)
class Block:
    """A fenced block of a tutorial: run (``bash``, ``python``), saved as a file (a
    ``code-block`` with ``:caption: FILE``) or shown only (``text``: output, placeholders)."""

    language: str
    code: str
    file: str | None
    line: int


def tutorial_blocks(page: Path) -> list[Block]:
    from markdown_it import MarkdownIt

    blocks = []
    for token in MarkdownIt("commonmark").parse(page.read_text()):
        if token.type != "fence":
            continue
        info = token.info.split()
        language, file, code = (info[0] if info else ""), None, token.content
        if language == "{code-block}":
            language = info[1]
            options, _, code = code.partition("\n\n")
            file = dict(re.findall(r"^:(\w+): *(.*)$", options, re.MULTILINE)).get("caption")
        blocks.append(Block(language, code, file, token.map[0] + 1))
    return blocks


def tutorial_environment(fmu_dir: Path) -> dict[str, str]:
    """What the tutorials' set-up gives a shell: the venv's bin on PATH, the FMU folder."""
    env = dict(os.environ)
    env.update(PATH=f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}",
               SMARTPLATE_FMUS=str(fmu_dir), MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
    return env


def run_tutorial(page: Path, fmu_dir: Path, folder: Path) -> None:
    """Every bash and python block of a page in order, in one empty folder, the captioned
    blocks saved as files; an AssertionError says which block failed and what it printed."""
    env = tutorial_environment(fmu_dir)
    ran = 0
    for block in tutorial_blocks(page):
        where = f"{page.relative_to(ROOT)}:{block.line}"
        if block.file is not None:
            (folder / block.file).write_text(block.code)
            continue
        if block.language == "bash":
            command = ["bash", "-euo", "pipefail", "-c", block.code]
        elif block.language == "python":
            command = [sys.executable, "-c", block.code]
        else:
            assert block.language == "text", f"{where}: a {block.language!r} block neither " \
                "runs nor is saved; use bash, python, a captioned code-block or text"
            continue
        proc = subprocess.Popen(command, cwd=folder, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            out, err = proc.communicate(timeout=BLOCK_TIMEOUT)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # the block's background processes too
            out, err = proc.communicate()
            raise AssertionError(f"{where} still running after {BLOCK_TIMEOUT} s:\n{block.code}"
                                 f"\n{out}\n{err}") from None
        assert proc.returncode == 0, \
            f"{where} failed ({proc.returncode}):\n{block.code}\n{out}\n{err}"
        ran += 1
    assert ran >= 3, f"{page.name}: only {ran} blocks run"


def build_site(fmu_dir: Path, out: Path) -> Path:
    """The site, built from scratch with warnings as errors, the FMU reference from
    ``fmu_dir``'s FMUs."""
    done = subprocess.run(
        [sys.executable, "-m", "sphinx", "-E", "-W", "--keep-going", "-q", "-b", "html",
         "-D", f"smartplate_fmus={fmu_dir}", str(DOCS), str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"the site does not build:\n{done.stdout}\n{done.stderr}"
    return out


# The jobs start longest first, so that the two lanes end together.
LONGEST_FIRST = ("studies", "site", "paper-scenario", "frequency-responses")


@pytest.fixture(scope="module")
def docs_jobs(request: pytest.FixtureRequest, fmu_dir: Path,
              tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201 - dict of futures
    """The site build and the selected tutorials, two at a time (they are subprocesses that
    measure nothing), started when the first test of this module needs one of them."""
    here = request.module.__name__
    selected = [item for item in request.session.items if item.module.__name__ == here]
    pages = {item.callspec.params["page"].stem for item in selected
             if hasattr(item, "callspec") and "page" in item.callspec.params}
    keys = [*sorted(pages), *(["site"] if any("site" in i.fixturenames for i in selected) else [])]
    keys.sort(key=lambda k: LONGEST_FIRST.index(k) if k in LONGEST_FIRST else len(LONGEST_FIRST))
    by_stem = {page.stem: page for page in TUTORIALS}
    pool = ThreadPoolExecutor(max_workers=2)
    jobs = {}
    for key in keys:
        folder = tmp_path_factory.mktemp(key)
        jobs[key] = pool.submit(build_site, fmu_dir, folder) if key == "site" else \
            pool.submit(run_tutorial, by_stem[key], fmu_dir, folder)
    yield jobs
    pool.shutdown(wait=True, cancel_futures=True)


@pytest.mark.slow
@pytest.mark.parametrize("page", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_every_tutorial_runs_as_written(page: Path, docs_jobs: dict) -> None:
    docs_jobs[page.stem].result()


def test_tutorial_blocks_are_found_with_their_files() -> None:
    """The block reader sees what the own-controller tutorial asks for: three files, then the
    commands that use them."""
    blocks = tutorial_blocks(DOCS / "tutorials" / "own-controller.md")
    assert [b.file for b in blocks if b.file] == ["rate_feedback.py", "rate_feedback.c",
                                                  "modelDescription.xml"]
    assert blocks[0].code.startswith("from pythonfmu import")
    assert any("pythonfmu build" in b.code for b in blocks if b.language == "bash")


@pytest.fixture(scope="module")
def site(docs_jobs: dict) -> Path:
    return docs_jobs["site"].result()


@pytest.mark.slow
def test_the_site_builds_with_warnings_as_errors(site: Path) -> None:
    pages = {p.relative_to(site).as_posix() for p in site.rglob("*.html")}
    sources = {p.relative_to(DOCS).with_suffix(".html").as_posix() for p in DOCS.rglob("*.md")}
    assert sources <= pages, f"pages not built: {sorted(sources - pages)}"


def html_tree(path: Path):  # noqa: ANN201 - lxml element
    from lxml import html as lxml_html

    return lxml_html.parse(str(path)).getroot()


def cell_text(element) -> str:  # noqa: ANN001 - lxml element
    return " ".join(element.text_content().split())


def declared_variables(fmu: Path) -> list[tuple[str, ...]]:
    """The variables of an FMU as its modelDescription.xml declares them, read with lxml alone:
    name, causality, variability, type, unit (its own or its declared type's), start, min, max,
    description (FMI 2.0 defaults filled in)."""
    from lxml import etree

    with zipfile.ZipFile(fmu) as z:
        root = etree.fromstring(z.read("modelDescription.xml"))
    type_units = {t.get("name"): child.get("unit")
                  for t in root.iterfind("TypeDefinitions/SimpleType") for child in t}
    rows = []
    for sv in root.iterfind("ModelVariables/ScalarVariable"):
        typed = sv[0]
        unit = typed.get("unit") or type_units.get(typed.get("declaredType")) or ""
        if typed.tag != "Real":
            unit = ""
        rows.append((sv.get("name"), sv.get("causality", "local"),
                     sv.get("variability", "continuous"), typed.tag, unit,
                     typed.get("start", ""), typed.get("min", ""), typed.get("max", ""),
                     " ".join((sv.get("description") or "").split())))
    return rows


def number_or_text(cell: str) -> object:
    try:
        return float(cell)
    except ValueError:
        return cell.lower() if cell.lower() in ("true", "false") else cell


@pytest.mark.slow
def test_the_fmu_reference_lists_every_variable_of_every_fmu_and_nothing_else(
        site: Path, fmu_dir: Path) -> None:
    page = html_tree(site / "reference" / "fmus.html")
    fmus = sorted(fmu_dir.glob("*.fmu"))
    assert len(fmus) >= 8
    for fmu in fmus:
        section = page.xpath(f"//section[h2[contains(., '{fmu.name}')]]")
        assert len(section) == 1, f"no section for {fmu.name}"
        tables = section[0].xpath(".//table")
        assert len(tables) == 1
        header = [cell_text(c) for c in tables[0].xpath(".//thead//th")]
        assert header == ["name", "causality", "variability", "type", "unit", "start", "min",
                          "max", "description"]
        shown = [tuple(cell_text(c) for c in row.xpath("./td"))
                 for row in tables[0].xpath(".//tbody/tr")]
        declared = declared_variables(fmu)
        assert [r[0] for r in shown] == [r[0] for r in declared], fmu.name
        for got, want in zip(shown, declared, strict=True):
            assert [number_or_text(c) for c in got] == [number_or_text(c) for c in want], \
                f"{fmu.name}: {got} != {want}"
    sections = page.xpath("//section[h2]/h2")
    assert len(sections) == len(fmus), "the reference lists an FMU that is not built"


HELP_SCRIPT = """
import contextlib, io, sys
from cosim.cli import main, parser
commands = [[]] + [[name] for name in parser()._subparsers._group_actions[0].choices]
for argv in commands:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
        main([*argv, "--help"])
    print("\\x00" + " ".join(["cosim", *argv]) + "\\x01" + out.getvalue(), end="")
"""


@pytest.mark.slow
def test_the_cli_reference_is_what_help_prints(site: Path) -> None:
    done = subprocess.run([sys.executable, "-c", HELP_SCRIPT], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "COLUMNS": HELP_COLUMNS}, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    helps = dict(part.split("\x01", 1) for part in done.stdout.split("\x00")[1:])
    assert len(helps) >= 12 and "cosim sweep" in helps
    page = html_tree(site / "guide" / "cli.html")
    for command, text in helps.items():
        section = page.xpath(f"//section[h2[normalize-space(text())='{command}']]")
        assert len(section) == 1, f"no section for {command}"
        shown = section[0].xpath(".//pre")[0].text_content()
        assert shown.rstrip() == text.rstrip(), f"{command}: the reference is not --help"
    assert len(page.xpath("//section[h2]")) == len(helps)


@pytest.mark.slow
def test_every_internal_link_and_image_resolves(site: Path) -> None:
    broken, ids = [], {}
    for page in site.rglob("*.html"):
        tree = html_tree(page)
        for attribute, element in [("href", a) for a in tree.iter("a")] + \
                [("src", img) for img in tree.iter("img")]:
            target = element.get(attribute)
            if not target:
                continue
            parts = urlsplit(target)
            if parts.scheme or parts.netloc or target.startswith("mailto:"):
                continue
            path = (page.parent / unquote(parts.path)).resolve() if parts.path else page
            if path.is_dir():
                path = path / "index.html"
            if not path.is_file():
                broken.append(f"{page.relative_to(site)}: {target}")
                continue
            if parts.fragment and path.suffix == ".html":
                if path not in ids:
                    ids[path] = set(html_tree(path).xpath("//@id"))
                if unquote(parts.fragment) not in ids[path]:
                    broken.append(f"{page.relative_to(site)}: {target} (no such anchor)")
    assert not broken, "\n".join(broken)


@pytest.fixture()
def served(site: Path):  # noqa: ANN201 - the base URL
    server = ThreadingHTTPServer(("127.0.0.1", 0),
                                 partial(QuietHandler, directory=str(site)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_port}"
    server.shutdown()
    server.server_close()


class QuietHandler(SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:  # noqa: A002
        pass


# Chromium as root needs --no-sandbox; the rest keeps it off the (closed) network.
CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update",
                  "--disable-sync"]


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium (Debian package chromium; "
                    ".ci/run installs it)")
def test_a_real_browser_renders_the_navigation_and_a_figure(served: str,
                                                            tmp_path: Path) -> None:
    """Debian's chromium, headless, driven by Playwright: the analysis page shows the site's
    navigation and its Bode figure (loaded, not a broken image), in a screenshot whose
    navigation and figure regions are not blank."""
    from matplotlib import image
    from playwright.sync_api import sync_playwright

    shot = tmp_path / "analysis.png"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(f"{served}/guide/analysis.html", wait_until="load")
            nav = page.locator(".sidebar-tree")
            assert nav.is_visible()
            titles = [" ".join(t.split()) for t in nav.locator("a").all_inner_texts()]
            assert {"Getting started", "Tutorials", "User guide", "Reference",
                    "Control analysis"} <= set(titles), titles
            figure = page.locator("img[src*='bode_dvf']")
            figure.scroll_into_view_if_needed()
            assert figure.evaluate("img => img.complete && img.naturalWidth > 0")
            page.screenshot(path=str(shot))
            nav_box, figure_box = nav.bounding_box(), figure.bounding_box()
        finally:
            browser.close()
    pixels = image.imread(shot)[..., :3]

    def region(box: dict) -> object:
        top, left = max(int(box["y"]), 0), max(int(box["x"]), 0)
        return pixels[top:top + int(box["height"]), left:left + int(box["width"])]

    navigation, bode = region(nav_box), region(figure_box)
    assert navigation.size and bode.size, "navigation or figure outside the screenshot"
    assert navigation.min() < 0.5, "no text drawn in the navigation"
    colored = (bode.max(axis=-1) - bode.min(axis=-1)) > 0.3
    assert colored.mean() > 0.002, "the figure's coloured curves are not in the screenshot"


def test_the_readme_is_short_and_links_into_the_docs() -> None:
    readme = (ROOT / "README.md").read_text()
    assert len(readme.encode()) <= 15_000
    for target in re.findall(r"\]\((docs/[^)#]+)", readme):
        assert (ROOT / target).exists(), f"README links to a missing {target}"
    assert "docs/index.md" in readme


def test_the_plate_fmu_page_explains_every_variable_of_the_plate(plate_fmu: Path) -> None:
    """The hand-written table of what the plate's variables mean names every variable of the
    built Plate.fmu once, with its causality and variability, and nothing the FMU lacks."""
    rows = [[cell.strip() for cell in line.strip("|").split("|")]
            for line in (DOCS / "reference" / "plate-fmu.md").read_text().splitlines()
            if line.startswith("| `")]
    assert len(rows) >= 15
    declared = {row[0]: row for row in declared_variables(plate_fmu)}
    explained: dict[str, str] = {}
    for names, causality, variability, *_ in rows:
        for name in re.findall(r"`([^`]+)`", names):
            pattern = re.compile(re.escape(name).replace(r"\[i\]", r"\[\d+\]")
                                 .replace(r"\[k\]", r"\[\d+\]") + "$")
            matched = [v for v in declared if pattern.match(v)]
            assert matched, f"the page explains {name}, which Plate.fmu does not have"
            for variable in matched:
                assert variable not in explained, f"{variable} explained twice"
                explained[variable] = name
                _, fmu_causality, fmu_variability, *_ = declared[variable]
                assert causality.split()[0] == fmu_causality, (variable, causality)
                assert variability == fmu_variability, (variable, variability)
    assert sorted(explained) == sorted(declared), \
        f"not explained: {sorted(set(declared) - set(explained))}"
