"""The console's routes and static files, without a browser.

Checks that ``mount_pages`` serves every page and the static files, that nothing is
fetched from the internet (no absolute URLs, every import resolves to a local module
that exports the imported names), and that every label points at a field.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from web.pages import PAGES, STATIC_DIR, mount_pages


@pytest.fixture(scope="module")
def client() -> TestClient:
    app = FastAPI()
    mount_pages(app, viewer_port=8123)
    return TestClient(app)


@pytest.mark.parametrize(
    ("path", "page"),
    [
        ("/login", "login.html"),
        ("/patients", "patients.html"),
        ("/patients/42", "patient.html"),
        ("/sessions/7", "session.html"),
        ("/sessions/new", "session.html"),
        ("/sessions/7/review", "review.html"),
    ],
)
def test_each_route_serves_its_page(client: TestClient, path: str, page: str) -> None:
    r = client.get(path)
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    assert r.text == (STATIC_DIR / page).read_text()
    script = page.removesuffix(".html") + ".js"
    assert f'<script type="module" src="/static/js/{script}"></script>' in r.text


def test_root_redirects_and_config(client: TestClient) -> None:
    r = client.get("/", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == "/patients"
    assert client.get("/console/config.json").json() == {
        "api_base": "/api/v1",
        "viewer_port": 8123,
    }


def test_static_files_are_served_with_their_types(client: TestClient) -> None:
    js = client.get("/static/js/api.js")
    assert js.status_code == 200 and "javascript" in js.headers["content-type"]
    css = client.get("/static/css/console.css")
    assert css.status_code == 200 and css.headers["content-type"].startswith("text/css")
    assert client.get("/static/js/nope.js").status_code == 404


def test_page_table_matches_files() -> None:
    for filename in PAGES.values():
        assert (STATIC_DIR / filename).is_file()


def _static(ext: str) -> list[Path]:
    return sorted(STATIC_DIR.rglob(f"*.{ext}"))


def test_nothing_comes_from_the_internet() -> None:
    files = _static("html") + _static("js") + _static("css")
    assert len(files) >= 10
    for f in files:
        text = f.read_text()
        assert not re.search(r"https?://", text), f"absolute URL in {f.name}"
        assert "@import" not in text and "url(" not in text, f"external resource in {f.name}"
    for f in _static("html"):
        for ref in re.findall(r'(?:src|href)="([^"#]+)"', f.read_text()):
            assert ref.startswith("/static/"), f"{f.name} loads {ref}"
            assert (STATIC_DIR / ref.removeprefix("/static/")).is_file(), ref


_IMPORT = re.compile(r'import\s*\{([^}]*)\}\s*from\s*"([^"]+)"', re.S)
_EXPORT = re.compile(r"export\s+(?:async\s+)?(?:function|class|const|let)\s+(\w+)")


def test_every_import_resolves_to_a_local_export() -> None:
    js = {p.name: p.read_text() for p in _static("js")}
    exports = {name: set(_EXPORT.findall(text)) for name, text in js.items()}
    n = 0
    for name, text in js.items():
        for names, spec in _IMPORT.findall(text):
            assert spec.startswith("./"), f"{name} imports {spec}"
            target = spec.removeprefix("./")
            assert target in js, f"{name} imports missing {spec}"
            for imported in (s.strip() for s in names.split(",") if s.strip()):
                assert imported in exports[target], f"{name}: {target} has no export {imported}"
                n += 1
    assert n > 20


def test_labels_point_at_fields() -> None:
    for f in _static("html"):
        text = f.read_text()
        ids = set(re.findall(r'id="([^"]+)"', text))
        for target in re.findall(r'<label for="([^"]+)"', text):
            assert target in ids, f"{f.name}: label for missing #{target}"
        assert '<html lang="en">' in text
        assert 'name="viewport"' in text
