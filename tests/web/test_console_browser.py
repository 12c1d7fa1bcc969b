"""The clinician console in Debian's chromium, driven by Playwright, at 1366 and 768 px.

One flow; on each page the layout is checked (and photographed) at both widths.

Flow: sign in (a wrong password shows the API's message), create a patient (a bad
field is refused in the form, a duplicate code by the API), plan and start a reaching
game, watch the live values change, find the STOP button on every page while it runs,
press it (and its alarm), then find the session in the patient's history with its
trials, the trial's speed profile and path, the progress charts and the impairment map.

The API is the stub of ``console_stub`` (the contract of the service), served with the
real pages by uvicorn in a thread on 127.0.0.1. Screenshots go to artifacts/screenshots/.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from browser_helpers import CHROMIUM, SHOTS, check_widths, launch
from console_stub import EMAIL, PASSWORD, ServerThread, StubState, make_stub_app

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        shutil.which(CHROMIUM) is None,
        reason="Debian's chromium is not installed (apt-get install -y chromium)",
    ),
]
playwright_api = pytest.importorskip("playwright.sync_api")


def test_console_flow() -> None:
    expect = playwright_api.expect
    SHOTS.mkdir(parents=True, exist_ok=True)
    state = StubState()
    app = make_stub_app(state)
    with ServerThread(app) as srv, playwright_api.sync_playwright() as p:
        ctx = launch(p)
        page = ctx.new_page()
        errors: list[str] = []
        foreign: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on(
            "request",
            lambda r: (
                None
                if r.url.startswith((srv.url, "ws://127.0.0.1", "data:", "blob:"))
                or re.match(r"http://127\.0\.0\.1:1/", r.url)  # the stub's (absent) viewer
                else foreign.append(r.url)
            ),
        )

        # Not signed in: every page sends the browser to sign-in.
        page.goto(srv.url + "/patients")
        page.wait_for_url("**/login?next=%2Fpatients")
        page.fill("#email", EMAIL)
        page.fill("#password", "wrong")
        page.click("button[type=submit]")
        expect(page.locator("#login-msg")).to_have_text("wrong email or password")
        page.fill("#password", PASSWORD)
        page.click("button[type=submit]")
        page.wait_for_url("**/patients")
        expect(page.locator("#who")).to_contain_text(EMAIL)
        check_widths(page, "stub_patients", stop=False)
        # No session runs: no STOP button on the list.
        expect(page.locator("#estop")).to_be_hidden()

        # Create a patient: the form refuses a bad arm length before asking the API.
        page.fill("#new-code", "P-001")
        page.fill("#new-upper_arm_length_m", "2")
        page.click("#create button[type=submit]")
        expect(page.locator("#new-upper_arm_length_m-err")).to_have_text("At most 0.45.")
        assert not state.patients
        page.fill("#new-upper_arm_length_m", "0.31")
        page.click("#create button[type=submit]")
        page.wait_for_url(re.compile(r".*/patients/1$"))
        expect(page.locator("#title")).to_have_text("Patient P-001")
        assert state.patients[1]["upper_arm_length_m"] == pytest.approx(0.31)
        expect(page.locator("#map-meta")).to_contain_text("No impairment map yet")
        check_widths(page, "stub_patient_new", stop=False)
        # A duplicate code: the API's message is shown beside the form.
        page.goto(srv.url + "/patients")
        page.fill("#new-code", "P-001")
        page.click("#create button[type=submit]")
        expect(page.locator("#new-msg")).to_have_text("a patient with code P-001 exists")
        expect(page.locator("#patients tbody tr")).to_have_count(1)
        page.fill("#q", "nobody")
        page.click("#search button")
        expect(page.locator("#patients tbody")).to_contain_text("No patients match.")
        page.goto(srv.url + "/patients/1")

        # Plan a reaching game with its difficulty, then start it.
        page.click("#new-session")
        page.wait_for_url("**/sessions/new?patient_id=1")
        expect(page.locator("#estop")).to_be_visible()  # the session page always has it
        page.select_option("#task-kind", "reach_game")
        page.select_option("#task-target_set", "grid")
        page.fill("#task-reach_range_m", "0.12")
        page.fill("#task-kp_scale", "0.8")
        page.fill("#task-forgetting", "0.05")
        page.click("#plan")
        page.wait_for_url(re.compile(r".*/sessions/1$"))
        task = state.sessions[1]["task"]
        assert task["kind"] == "reach_game"
        assert task["options"]["target_set"] == "grid"
        assert task["options"]["reach_range_m"] == pytest.approx(0.12)
        assert task["options"]["assistance"]["kp_scale"] == pytest.approx(0.8)
        assert task["options"]["forgetting"] == pytest.approx(0.05)
        page.click("#start")
        expect(page.locator("#mode")).to_have_text("active")
        assert ("start", "1") in state.calls

        # Live values change (the stub's hand moves on a circle) and the charts redraw.
        page.wait_for_function("Number(document.getElementById('live').dataset.messages) > 5")
        x1 = page.locator("#live-x").inner_text()
        t1 = float(page.locator("#live-t").inner_text())
        page.wait_for_function(
            f"Number(document.getElementById('live-t').textContent) > {t1 + 0.5}"
        )
        assert page.locator("#live-x").inner_text() != x1
        expect(page.locator("#live-score")).not_to_have_text("–")
        expect(page.locator("#supervisor")).to_have_text("ok")
        # The 3D view is the viser client on the viewer port the runtime reports.
        assert page.locator("#viewer").get_attribute("src") == "http://127.0.0.1:1/"
        check_widths(page, "stub_session_running", stop=True)

        # While the session runs, every page shows STOP.
        for path in ("/patients", "/patients/1", "/sessions/1/review"):
            page.goto(srv.url + path)
            page.wait_for_selector("#estop", state="visible")
            check_widths(page, "", stop=True, shot=False)
        page.goto(srv.url + "/sessions/1")
        expect(page.locator("#mode")).to_have_text("active")

        # STOP with the keyboard shortcut from the page body, not while typing.
        page.locator("#task-duration_s").focus()
        page.keyboard.press("Space")
        assert ("estop", "") not in state.calls
        page.locator("body").click(position={"x": 5, "y": 300})
        page.keyboard.press("Escape")
        expect(page.locator("#mode")).to_have_text("estopped")
        assert ("estop", "") in state.calls
        expect(page.locator(".estop-note")).to_contain_text("E-stop sent")
        # Its alarm must be acknowledged.
        alarm = page.locator("#alarms .alarm")
        expect(alarm).to_contain_text("Emergency stop by the operator")
        alarm.get_by_role("button", name="Acknowledge").click()
        expect(page.locator("#alarms")).to_have_text("No active alarms.")
        assert ("ack", "1") in state.calls
        page.click("#reset")
        expect(page.locator("#mode")).to_have_text("inactive")
        check_widths(page, "stub_session_stopped", stop=True)

        # The session in the history: trials, metrics, a trial's speed and path.
        page.goto(srv.url + "/patients/1")
        row = page.locator("#sessions tbody tr").first
        expect(row).to_contain_text("completed")
        expect(row).to_contain_text("reach_game")
        expect(page.locator("#progress canvas")).to_have_count(7)
        expect(page.locator("#map .heat-slice canvas")).to_have_count(3)
        expect(page.locator("#map figcaption").first).to_contain_text("z = 0 cm")
        expect(page.locator("#map .heat-legend")).to_contain_text("F_z (N)")
        expect(page.locator("#map-meta")).to_contain_text("max |F| 8.0 N")
        # The top slice really is coloured: read a pixel of its first cell.
        page.wait_for_function(
            "(() => { const c = document.querySelector('#map canvas.heat');"
            " const d = c.getContext('2d').getImageData(c.width * 0.2, c.height * 0.1, 1, 1)"
            ".data; return d[3] === 255 && !(d[0] === d[1] && d[1] === d[2]); })()"
        )
        check_widths(page, "stub_patient", stop=False)
        row.get_by_role("link", name="Review").click()
        page.wait_for_url("**/sessions/1/review")
        expect(page.locator("#trials tbody tr")).to_have_count(6)
        expect(page.locator("#summary")).to_contain_text("Success rate0.667")
        expect(page.locator("#trial-no")).to_have_text("0")
        page.locator("#trials tbody tr").nth(3).get_by_role("button", name="Show").click()
        expect(page.locator("#trial-no")).to_have_text("3")
        expect(page.locator("#trials tbody tr.selected")).to_have_count(1)
        href = page.locator("#csv").get_attribute("href")
        assert href == "/api/v1/sessions/1/export.csv"
        with page.expect_download() as dl:
            page.click("#csv")
        assert Path(dl.value.path()).read_text().startswith("trial,reached")
        check_widths(page, "stub_review", stop=False)

        # Sign out: the token is gone and pages send the browser back to sign-in.
        page.get_by_role("button", name="Sign out").click()
        page.wait_for_url("**/login")
        page.goto(srv.url + "/patients/1")
        page.wait_for_url("**/login?next=%2Fpatients%2F1")

        assert errors == []
        assert foreign == [], f"pages fetched from elsewhere: {foreign}"
        ctx.close()
