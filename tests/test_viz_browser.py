"""The console and the report's replay in a real headless Chromium (Playwright), checked by pixels and state.

One console (Puma 560, simple shapes, an in-process controller at 300 Hz) serves every test of the
module; each test opens its own tabs. The mouse drags in the page hit the gizmo's x arrow, found by
projecting it with the camera the browser reports. Screenshots are written to out/screenshots/.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from playwright import sync_api

import viz_browser as vb
from robustik import Undamped, robots

W, H = 900, 600
PAGE_TIMEOUT_MS = 90_000  # what a page action may take (the assertions do not depend on it)


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = vb.launch(p)
        yield b
        b.close()


@pytest.fixture(scope="module")
def console():
    from robustik.sim.workspace import Workspace
    from robustik.viz.arm import arm_visual
    from robustik.viz.console import Console
    from robustik.viz.teleop import LocalBackend, TeleopLoop

    robot = robots.get("puma560")
    loop = TeleopLoop(LocalBackend(robot), Workspace(robot).nominal_q)
    c = Console(loop, arm_visual(robot), port=0)
    c.start()
    yield c
    c.close()


def open_tab(browser, console):
    """A new tab on the console; returns (page, its client id)."""
    before = set(console.server.get_clients())
    page = browser.new_page(viewport={"width": W, "height": H})
    # Software WebGL on a shared 2-core machine can take a while to draw a frame: Playwright's
    # 30 s default for clicks and screenshots timed out there while another job ran.
    page.set_default_timeout(PAGE_TIMEOUT_MS)
    page.goto(console.url)
    page.wait_for_selector("canvas", timeout=60_000)
    assert vb.wait_until(lambda: set(console.server.get_clients()) - before, timeout=30)
    (cid,) = set(console.server.get_clients()) - before
    page.get_by_text("You have control", exact=False).or_(page.get_by_text("Watching")).first.wait_for(
        timeout=PAGE_TIMEOUT_MS
    )
    time.sleep(1.0)  # the camera and the scene arrive
    # The viewer's notice that WebGL runs in software covers part of the view: close it.
    notice = page.locator(".mantine-Notification-root", has_text="Software WebGL").locator("button")
    if notice.count():
        notice.first.click()
    return page, cid


def canvas_pixels(page) -> np.ndarray:
    return vb.pixels(page.locator("canvas").first.screenshot())


def gizmo_drag(console, cid: int, page, metres: float = 0.15, during=None):
    """Drag the gizmo's x arrow by about ``metres`` along its axis, with the mouse, in ``page``."""
    camera = console.server.get_clients()[cid].camera
    T = console.loop.command_pose
    s = 0.25 * console.robot.reach  # the gizmo's scale
    start = vb.project(camera, T[:3, 3] + 0.75 * s * T[:3, 0], W, H)
    end = vb.project(camera, T[:3, 3] + (0.75 * s + metres) * T[:3, 0], W, H)
    return vb.drag(page, start, end, during=during)


def settle(console, seconds: float = 0.6) -> None:
    time.sleep(seconds)


def make_owner(console, cid: int) -> None:
    loop = console.loop
    if loop.mode == "estop":
        loop.release_estop(loop.owner)
    if loop.owner != cid:
        if loop.owner is not None:
            loop.hand_over(loop.owner)
        assert loop.take_control(cid)
        console._refresh_clients()
    time.sleep(0.8)  # the gizmo arrives in the page


def test_a_mouse_drag_on_the_gizmo_moves_the_drawn_arm_and_the_plots(browser, console):
    page, cid = open_tab(browser, console)
    make_owner(console, cid)
    loop = console.loop
    before = canvas_pixels(page)
    assert vb.drawn_fraction(before) > 0.03  # the arm, the floor and the gizmo are drawn
    plot = page.locator(".uplot canvas").nth(3)  # the tracking error
    plot_before = vb.pixels(plot.screenshot())
    q0, T0 = loop.q, loop.command_pose
    mid = gizmo_drag(console, cid, page, during=lambda: loop.mode)
    assert mid == "follow"  # the arm follows while the gizmo is held
    settle(console)
    q1 = loop.q
    moved = np.linalg.norm(loop.device_pose[:3, 3] - T0[:3, 3])
    assert moved > 0.03, "the drag did not move the gizmo"
    assert np.max(np.abs(q1 - q0)) > 0.02, "the joints did not move"
    # Released: the arm holds where it is, and the gizmo comes back to the tool.
    assert loop.mode == "hold"
    time.sleep(0.3)
    np.testing.assert_allclose(loop.q, q1, atol=1e-9)
    gizmo = console._gizmos[cid]
    assert vb.wait_until(
        lambda: np.linalg.norm(np.asarray(gizmo.position) - console.robot.fk(loop.q)[:3, 3]) < 1e-6
    )
    after = canvas_pixels(page)
    assert vb.changed_fraction(before, after) > 0.003, "the drawing did not change when the arm moved"
    assert vb.wait_until(
        lambda: vb.changed_fraction(plot_before, vb.pixels(plot.screenshot())) > 0.002, timeout=5
    ), "the plots did not update"
    text = page.locator("body").inner_text()
    assert "control thread" in text and "p99" in text  # the period is measured and shown
    vb.save("console.png", page.screenshot())
    page.close()


def test_with_the_deadman_on_the_arm_reaches_the_gizmo_after_release(browser, console):
    page, cid = open_tab(browser, console)
    make_owner(console, cid)
    loop = console.loop
    page.get_by_role("checkbox").first.click()
    assert vb.wait_until(lambda: loop.deadman)
    gizmo_drag(console, cid, page, metres=0.1)
    assert vb.wait_until(
        lambda: np.linalg.norm(console.robot.fk(loop.q)[:3, 3] - loop.device_pose[:3, 3]) < 1e-4
    )
    assert loop.mode == "follow"
    page.get_by_role("checkbox").first.click()
    assert vb.wait_until(lambda: not loop.deadman and loop.mode == "hold")
    page.close()


def test_the_e_stop_stops_the_arm_from_any_tab_and_only_the_owner_releases_it(browser, console):
    owner, cid = open_tab(browser, console)
    make_owner(console, cid)
    watcher, wid = open_tab(browser, console)
    assert wid != cid and console.loop.owner == cid
    assert "Watching" in watcher.locator("body").inner_text()
    loop = console.loop
    watcher.get_by_role("button", name="E-STOP", exact=True).click()
    assert vb.wait_until(lambda: loop.mode == "estop")
    q = loop.q
    gizmo_drag(console, cid, owner)
    settle(console, 0.3)
    np.testing.assert_array_equal(loop.q, q)  # nothing is commanded
    watcher.get_by_role("button", name="Release e-stop", exact=True).click()
    watcher.get_by_text("Refused").first.wait_for(timeout=10_000)
    assert loop.mode == "estop"
    owner.get_by_role("button", name="Release e-stop", exact=True).click()
    assert vb.wait_until(lambda: loop.mode == "hold")
    np.testing.assert_allclose(loop.q, q, atol=1e-9)  # it holds where it stopped
    vb.save("console_estop_watcher.png", watcher.screenshot())
    owner.close()
    watcher.close()


def test_a_second_tab_cannot_command_until_control_is_handed_over(browser, console):
    first, cid = open_tab(browser, console)
    make_owner(console, cid)
    second, sid = open_tab(browser, console)
    loop = console.loop
    q = loop.q
    gizmo_drag(console, sid, second)  # the watcher has no gizmo: the drag only turns its camera
    settle(console, 0.3)
    np.testing.assert_allclose(loop.q, q, atol=1e-9)  # holding (rounding-level steps at most)
    assert loop.owner == cid
    second.get_by_role("button", name="Take control", exact=True).click(force=True)
    settle(console, 0.3)
    assert loop.owner == cid  # refused while the first tab has control
    first.get_by_role("button", name="Hand over control", exact=True).click()
    assert vb.wait_until(lambda: loop.owner is None)
    second.get_by_role("button", name="Take control", exact=True).click()
    assert vb.wait_until(lambda: loop.owner == sid)
    assert vb.wait_until(lambda: sid in console._gizmos)
    second.get_by_text("You have control").wait_for(timeout=10_000)
    time.sleep(1.0)
    q = loop.q
    gizmo_drag(console, loop.owner, second)
    settle(console)
    assert np.max(np.abs(loop.q - q)) > 0.02  # now it commands
    assert "Watching" in first.locator("body").inner_text()
    first.close()
    second.close()


def choose(page, label: str, option: str) -> None:
    """Pick ``option`` of the dropdown labelled ``label``, with the mouse."""
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def test_the_position_task_chosen_in_the_page_runs_and_the_console_reports_it(browser, console):
    page, cid = open_tab(browser, console)
    make_owner(console, cid)
    loop = console.loop
    redundancy = page.get_by_label("Redundancy", exact=True)
    assert redundancy.is_disabled()  # a 6-joint arm on the full pose has no joint to spare
    assert "Redundancy: no effect" in page.locator("body").inner_text()
    choose(page, "Task", "Position only")
    assert vb.wait_until(redundancy.is_enabled)  # with 3 rows it has 3 to spare
    page.get_by_text("3 to spare for the objective").wait_for(timeout=10_000)
    choose(page, "Redundancy", "Posture")
    page.get_by_role("button", name="Apply settings", exact=True).click()
    b = loop.backend
    assert vb.wait_until(lambda: (b.task, b.redundancy) == ("position", "Posture"))
    np.testing.assert_array_equal(b.controller.task_mask, [1, 1, 1, 0, 0, 0])
    page.get_by_text("task: Position only (3 rows, base frame) · redundancy: Posture").wait_for(
        timeout=10_000
    )
    # The error plot marks the rotation as no part of the task (its legend), not as an error.
    page.locator(".uplot", has_text="rotation: free (not in the task)").wait_for(timeout=10_000)
    # With the deadman on, the arm reaches the gizmo's position after the drag (its orientation free).
    page.get_by_role("checkbox").first.click()
    assert vb.wait_until(lambda: loop.deadman)
    q0, T0 = loop.q, loop.command_pose
    gizmo_drag(console, cid, page, metres=0.1)
    assert np.linalg.norm(loop.device_pose[:3, 3] - T0[:3, 3]) > 0.03, "the drag did not move the gizmo"
    assert vb.wait_until(
        lambda: np.linalg.norm(console.robot.fk(loop.q)[:3, 3] - loop.device_pose[:3, 3]) < 1e-6
    )
    assert np.max(np.abs(loop.q - q0)) > 0.02
    page.get_by_role("checkbox").first.click()
    assert vb.wait_until(lambda: not loop.deadman and loop.mode == "hold")
    vb.save("console_position_task.png", page.screenshot())
    loop.configure(cid, task="pose", redundancy="Foresight")  # as the other tests expect
    # The panel shows the settings of the controller that runs, however it was configured.
    assert vb.wait_until(lambda: page.get_by_label("Task", exact=True).input_value() == "Full pose")
    assert vb.wait_until(redundancy.is_disabled)
    page.get_by_text("task: Full pose (6 rows, base frame)").wait_for(timeout=10_000)
    page.close()


def test_the_report_replay_plays_offline_and_shows_the_arm(browser, tmp_path):
    from robustik.sim.report import ScenarioFigures, write_html
    from robustik.sim.runner import run_scenario
    from robustik.sim.scenarios import build_scenario
    from robustik.viz.replay import replay_block

    robot = robots.get("puma560")
    sc = build_scenario(robot, "wrist", quick=True)
    runs = [run_scenario(robot, None, sc), run_scenario(robot, Undamped, sc)]
    fig = ScenarioFigures(sc, replay=replay_block(robot, runs))
    path = write_html(
        tmp_path / "report.html",
        robot_name=robot.name,
        ours="Paper",
        metrics=[],
        claims=[],
        others_win=[],
        figures=[fig],
        meta={},
    )
    context = browser.new_context(offline=True, viewport={"width": 1000, "height": 800})
    page = context.new_page()
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(path.as_uri())
    block = page.locator(".robustik-replay").first
    canvas = block.locator("canvas")
    block.scroll_into_view_if_needed()
    first = vb.pixels(canvas.screenshot())
    assert vb.drawn_fraction(first, (255, 255, 255)) > 0.02  # the arms, the floor, the command
    assert canvas.get_attribute("data-frame") == "0"
    block.locator(".rr-play").click()
    assert vb.wait_until(lambda: int(canvas.get_attribute("data-frame")) > 10, timeout=10)
    playing = vb.pixels(canvas.screenshot())
    assert vb.changed_fraction(first, playing) > 0.002  # the arms moved
    box = canvas.bounding_box()
    block.locator(".rr-play").click()  # pause, then turn the view with the mouse
    paused = vb.pixels(canvas.screenshot())
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    vb.drag(page, (cx, cy), (cx + 120, cy + 30))
    turned = vb.pixels(canvas.screenshot())
    assert vb.changed_fraction(paused, turned) > 0.01
    vb.save("replay.png", block.screenshot())
    assert all(url.startswith("file://") for url in requests), requests  # nothing from the network
    assert not errors
    context.close()
