"""The console against the real service on the real runtime: ``server.compose.
build_services`` with SQLite in a temporary directory, the simulated rig and its
simulated patient, the 1 kHz ``Runtime`` in its thread on the wall clock, the pages and
the viser scene (``web.scene.ArmScene``), exactly as ``pneuwrex serve`` wires them.

One flow; each page is checked (and photographed) at 1366 and 768 px: sign in, create
a patient, plan and start a reaching game, see
live values and the score change and the 3D view load, STOP on every page while it runs,
press STOP, acknowledge the e-stop alarm, reset; then the aborted session in the
history with its recorded trials and metrics, a trial's speed and path, the progress
charts and the impairment map the service saved.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from pathlib import Path

import pytest
from browser_helpers import CHROMIUM, SHOTS, check_widths, launch
from console_stub import ServerThread, free_port

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        shutil.which(CHROMIUM) is None,
        reason="Debian's chromium is not installed (apt-get install -y chromium)",
    ),
]
playwright_api = pytest.importorskip("playwright.sync_api")
server_main = pytest.importorskip("server.main", reason="the service (server/main.py) is absent")

from control.runtime.api import Mode  # noqa: E402
from server import security  # noqa: E402
from server.compose import build_services  # noqa: E402
from server.config import Settings  # noqa: E402
from server.db import make_engine  # noqa: E402
from server.models import Base, Clinic, User  # noqa: E402

EMAIL = "clinician@example.org"
PASSWORD = "correct-horse-battery"


#: Bound on the controller's first tick (numba compiles it when its cache is cold), s.
FIRST_TICK_S = 240.0
#: Bound on the simulated patient's reaches: the first one lifts the vented arm from
#: where it rests (some 0.6 m below the targets), ms.
REACH_MS = 45_000


def _build(tmp: Path):
    url = f"sqlite:///{tmp / 'pneuwrex.db'}"
    engine = make_engine(url)
    Base.metadata.create_all(engine)
    engine.dispose()
    settings = Settings(database_url=url, viewer_port=free_port(), map_snapshot_period_s=1.0)
    # The loop runs in its own process, as `pneuwrex serve` runs it: as a thread beside the
    # server and a rendering browser it is late often enough to upset the simulated arm.
    return build_services(settings, with_scene=True, seed=0, process=True)


def _seed_user(app) -> None:
    with app.state.session_factory() as db:
        clinic = Clinic(name="Test clinic")
        db.add(clinic)
        db.flush()
        db.add(
            User(
                clinic_id=clinic.id,
                email=EMAIL,
                password_hash=security.hash_password(PASSWORD),
                role="clinician",
            )
        )
        db.commit()


def test_console_against_the_service() -> None:
    expect = playwright_api.expect
    SHOTS.mkdir(parents=True, exist_ok=True)
    services = _build(Path(tempfile.mkdtemp(prefix="pneuwrex-web-")))
    app, runtime, scene = services.app, services.runtime, services.scene
    services.start()
    try:
        assert runtime.wait_for(lambda: runtime.loop_stats().ticks > 0, FIRST_TICK_S)
        with ServerThread(app) as srv, playwright_api.sync_playwright() as p:
            _seed_user(app)  # after the lifespan started the service
            ctx = launch(p)
            ctx.set_default_timeout(15_000)
            page = ctx.new_page()
            errors: list[str] = []
            foreign: list[str] = []
            local = (srv.url, f"http://127.0.0.1:{scene.port}", "ws://127.0.0.1:")
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on(
                "request",
                lambda r: (
                    None if r.url.startswith((*local, "data:", "blob:")) else foreign.append(r.url)
                ),
            )

            page.goto(srv.url + "/")
            page.wait_for_url("**/login**")
            page.fill("#email", EMAIL)
            page.fill("#password", "not it")
            page.click("button[type=submit]")
            expect(page.locator("#login-msg")).to_be_visible()
            page.fill("#password", PASSWORD)
            page.click("button[type=submit]")
            page.wait_for_url("**/patients")
            check_widths(page, "real_patients", stop=False)

            page.fill("#new-code", "P-100")
            # The simulated patient's own measurements (11 in, 6 in, 40 N) to the form's
            # step. With the form's defaults (0.10 m, 30 N) the controller runs on a
            # geometry 5 cm off, and one run of five tripped on overpressure 21 s in.
            page.fill("#new-upper_arm_length_m", "0.28")
            page.fill("#new-shoulder_offset_m", "0.15")
            page.fill("#new-arm_weight_n", "40")
            page.click("#create button[type=submit]")
            page.wait_for_url(re.compile(r".*/patients/\d+$"))
            expect(page.locator("#title")).to_have_text("Patient P-100")
            patient_url = page.url
            page.goto(srv.url + "/patients")
            page.fill("#new-code", "P-100")
            page.click("#create button[type=submit]")
            expect(page.locator("#new-msg")).to_contain_text("P-100")  # the API's refusal
            page.goto(patient_url)

            page.click("#new-session")
            page.wait_for_url("**/sessions/new?patient_id=*")
            page.select_option("#task-kind", "reach_game")
            page.fill("#task-reach_range_m", "0.10")
            page.click("#plan")
            page.wait_for_url(re.compile(r".*/sessions/\d+$"))
            session_url = page.url
            page.click("#start")
            expect(page.locator("#mode")).to_have_text("active")
            assert runtime.wait_for(lambda: runtime.snapshot().task == "reach_game", 5.0)
            # The controller runs on the geometry typed into the form.
            patients = [e.data["patient"] for e in runtime.events_since(0)
                        if e.kind == "patient"]
            assert patients, "the session start set no patient"
            assert (patients[-1]["upper_arm_length_m"],
                    patients[-1]["shoulder_offset_m"]) == (0.28, 0.15)

            # Live values and the game's score move.
            page.wait_for_function(
                "Number(document.getElementById('live-score').textContent) >= 10",
                timeout=REACH_MS,
            )
            x1 = page.locator("#live-x").inner_text()
            page.wait_for_function(f"document.getElementById('live-x').textContent !== {x1!r}")
            expect(page.locator("#live-reached")).to_contain_text(" / ")
            # The 3D view: viser's own client, served by the scene's server.
            assert page.locator("#viewer").get_attribute("src") == (
                f"http://127.0.0.1:{scene.port}/"
            )
            frame = page.frame_locator("#viewer")
            expect(frame.locator("canvas").first).to_be_attached(timeout=20_000)
            # The game rests 0.5 s between targets, with no target drawn.
            assert runtime.wait_for(lambda: scene.handles["target"].visible, 10.0)
            assert scene.frames > 0
            page.wait_for_timeout(800)  # let the viewer draw before the picture
            # A viewport picture: a full-page one re-renders the WebGL view in software.
            check_widths(page, "real_session_running", stop=True, full_page=False)

            for path in ("/patients", patient_url.removeprefix(srv.url)):
                page.goto(srv.url + path)
                page.wait_for_selector("#estop", state="visible")
                check_widths(page, "", stop=True, shot=False)
            page.goto(session_url)
            expect(page.locator("#mode")).to_have_text("active")
            page.wait_for_function(
                "Number(document.getElementById('live-score').textContent) >= 30",
                timeout=REACH_MS,
            )
            page.click("#estop")
            expect(page.locator("#mode")).to_have_text("estopped")
            assert runtime.wait_for(lambda: runtime.snapshot().mode is Mode.ESTOPPED, 2.0)
            alarm = page.locator("#alarms .alarm").first
            expect(alarm).to_contain_text("estop")
            alarm.get_by_role("button", name="Acknowledge").click()
            expect(page.locator("#alarms")).to_have_text("No active alarms.")
            page.click("#reset")
            expect(page.locator("#mode")).to_have_text("inactive")

            page.goto(patient_url)
            row = page.locator("#sessions tbody tr").first
            expect(row).to_contain_text("aborted")
            expect(page.locator("#progress canvas")).to_have_count(7)
            expect(page.locator("#map .heat-slice canvas")).to_have_count(3)
            check_widths(page, "real_patient", stop=False)
            row.get_by_role("link", name="Review").click()
            page.wait_for_url("**/review")
            trials = page.locator("#trials tbody tr")
            # The first target may time out while the arm lifts; later ones are reached.
            expect(trials.filter(has_text="yes").first).to_be_visible()
            assert trials.count() >= 2
            expect(page.locator("#summary")).to_contain_text("Success rate")
            expect(page.locator("#trial-no")).to_have_text("0")
            with page.expect_download() as dl:
                page.click("#csv")
            assert dl.value.failure() is None
            check_widths(page, "real_review", stop=False)

            assert errors == []
            assert foreign == [], f"fetched from elsewhere: {foreign}"
            ctx.close()
    except Exception:
        # What the runtime did, for a failure that the browser alone does not explain.
        print("runtime events:", [(round(e.t_s, 3), e.kind, e.data.get("rule", ""))
                                  for e in runtime.events_since(0)
                                  if not e.kind.startswith("target_")])
        print("loop:", runtime.loop_stats())
        raise
    finally:
        services.stop()
