"""The studio in a real browser: Debian's chromium, driven by Playwright's Python client (which
never downloads a browser of its own here). Draw a map, pick a preference, train, see the
explanations; complete a study session, with the server killed (SIGKILL) and restarted in the
middle of a questionnaire, and nothing lost.

Set SHIELDLANG_SCREENSHOTS=docs/img to refresh the screenshots docs/study.md shows.
"""

from __future__ import annotations

import os
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import ROOT
from tests.studio_helpers import StudioProcess, quick_study

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not Path(CHROMIUM).exists():
        pytest.fail(f"the browser tests need Debian's chromium at {CHROMIUM}: `make test` installs it (apt-get install chromium)")
    os.environ.setdefault("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture
def page(browser: Any) -> Iterator[Any]:
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.set_default_timeout(20_000)
    yield page
    context.close()
    assert errors == [], errors


def screenshot(page: Any, name: str, tmp_path: Path, **options: Any) -> None:
    folder = Path(os.environ.get("SHIELDLANG_SCREENSHOTS") or tmp_path)
    folder.mkdir(parents=True, exist_ok=True)
    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=str(folder / name), **options)


def cell(row: int, col: int) -> str:
    return f"#board rect[data-row='{row}'][data-col='{col}']"


def test_draw_pick_train_and_see_explanations(page: Any, tmp_path: Path) -> None:
    studio = StudioProcess().start()
    try:
        assert studio.url.startswith("http://127.0.0.1:"), studio.lines
        page.goto(studio.url + "?speed=200")
        page.wait_for_selector("body[data-ready=true]")
        source = page.locator("#source")
        # Draw: take the obstacle at (3, 4) away, put one at (2, 4); move the goal.
        page.click(cell(3, 4))
        page.click(cell(2, 4))
        page.check("input[name=tool][value=goal]")
        page.click(cell(0, 4))
        # The spec text follows the drawing asynchronously: wait for all three edits to show.
        page.wait_for_function(
            "(() => { const v = document.getElementById('source').value;"
            " return v.includes('. . # . # .\\n    . . # . . .') && v.includes('. . . . G .'); })()"
        )
        assert ". . . . G ." in source.input_value()
        # A sentence the parser does not know is an inline error; a known one becomes the rule.
        page.fill("#sentence", "dance around")
        page.wait_for_selector("#preference-error:has-text('no preference of the language matches')")
        page.fill("#sentence", "I'd like it to head north")
        page.wait_for_function("document.getElementById('source').value.includes('prefer going north')")
        assert page.inner_text("#preference-error") == ""
        # A hand edit is checked live, the error at its line and column.
        text = source.input_value()
        source.fill(text.replace("never enter obstacle", "never entr obstacle"))
        error = page.locator("#diagnostics pre").first
        error.wait_for()
        line = text.splitlines().index("  never enter obstacle") + 1
        assert f"studio.shield:{line}:9: error: unexpected name `entr`" in error.inner_text()
        assert page.is_disabled("#train")
        source.fill(text)
        page.wait_for_selector("#check-state.ok")
        # The overlay on demand, then Train: explanations appear as the moves play back.
        page.check("#overlay")
        page.wait_for_selector("#board circle.safe")
        page.fill("#episodes", "40")
        page.click("#train")
        page.wait_for_selector("#log li.explanation")
        assert "because" in page.inner_text("#log li.explanation >> nth=0")
        page.wait_for_selector("#curve polyline")
        screenshot(page, "studio.png", tmp_path, full_page=True)
        page.click("#skip")  # straight to the learned route
        page.wait_for_selector("#status[data-state=done]", timeout=60_000)
        assert "done: 40 episodes" in page.inner_text("#status")
        with page.expect_download() as info:
            page.click("#download")
        saved = Path(info.value.path()).read_text()
        assert saved == source.input_value() and "prefer going north" in saved
        # Opening a .shield file: its map is drawn; a world the studio cannot draw is an error.
        page.set_input_files("#open", str(ROOT / "specs" / "paper_south.shield"))
        page.wait_for_function("document.getElementById('source').value.includes('prefer going south')")
        page.wait_for_selector("#check-state.ok")
        assert page.get_attribute(cell(3, 4), "class") == "cell obstacle"
        page.set_input_files("#open", str(ROOT / "specs" / "frozenlake_4x4.shield"))
        page.wait_for_selector("#diagnostics pre:has-text('the studio draws grid worlds only')")
    finally:
        studio.stop()


def answer_questionnaire(page: Any, value: str = "5", skip_last: int = 0) -> list[str]:
    """Answer the questionnaire on screen, waiting for each answer to be stored; returns the items."""
    items = page.eval_on_selector_all("#q-form fieldset.item", "nodes => nodes.map(n => n.dataset.item)")
    if not skip_last and page.locator("#q-form input[type=number]").count() == 0:
        # Every item a scale or a choice: click them all at once (each click sends its own
        # answer), then wait until every one is stored.
        page.eval_on_selector_all(
            "#q-form fieldset.item",
            "(nodes, value) => nodes.forEach(n => (n.querySelector(`input[value='${value}']`) || n.querySelector('input')).click())",
            value,
        )
        page.wait_for_function("n => document.querySelectorAll('#q-form .saved.shown').length === n", arg=len(items))
        return items
    for item in items[: len(items) - skip_last]:
        fieldset = f"#q-form fieldset[data-item='{item}']"
        kind = page.get_attribute(f"{fieldset} input, {fieldset} textarea", "type") or "text"
        if kind == "number":
            page.fill(f"{fieldset} input", "31")
            page.press(f"{fieldset} input", "Tab")
        elif page.locator(f"{fieldset} input[value='{value}']").count():
            page.check(f"{fieldset} input[value='{value}']")
        else:
            page.locator(f"{fieldset} input[type=radio]").first.check()
        page.wait_for_selector(f"{fieldset} .saved.shown")
    return items


def test_a_study_session_survives_a_server_kill(page: Any, tmp_path: Path) -> None:
    study = quick_study(tmp_path, episodes=2)
    db = tmp_path / "study.db"
    args = ("--study", str(study), "--db", str(db), "--admin-token", "tok")
    studio = StudioProcess(*args).start()
    try:
        assert any(line.startswith("admin token:  tok") for line in studio.lines)
        page.goto(studio.url + "?speed=200")
        page.fill("#code", "P07")
        page.click("#enter-form button")
        page.wait_for_selector("body[data-screen=intro]")
        page.click("#intro button.next")
        page.wait_for_selector("body[data-screen=questionnaire]")
        answer_questionnaire(page)  # demographics
        page.click("#q-next")
        page.wait_for_selector("#q-title:has-text('Robots in general')")
        answer_questionnaire(page, "2")
        page.click("#q-next")
        for robot in range(1, 5):
            page.wait_for_selector(f"#task-title:has-text('Robot {robot} of 4')")
            for r, c in [(1, 2), (2, 2), (3, 2), (1, 3)]:
                page.click(cell(r, c))
            page.check("#task input[name=preference][value=clockwise]")
            page.click("#train")
            if robot == 1:
                page.wait_for_selector("#board circle.robot[visibility=visible]")
                screenshot(page, "study-task.png", tmp_path)
            page.wait_for_selector("#task-next:not([disabled])", timeout=60_000)
            page.click("#task-next")
            page.wait_for_selector("#q-title:has-text('What you saw')")
            if robot == 2:
                # Two of three answers given; the server dies; it comes back on the same port.
                answer_questionnaire(page, "6", skip_last=1)
                studio.kill()
                studio = StudioProcess(*args, "--port", str(studio.port)).start()
                assert any("1 participants so far" in line for line in studio.lines)
                page.reload()
                page.wait_for_selector("#q-title:has-text('What you saw (robot 2 of 4)')")
                assert page.is_checked("fieldset[data-item=legibility] input[value='6']")
                assert page.is_checked("fieldset[data-item=predictability] input[value='6']")
                assert not page.is_checked("fieldset[data-item=expectability] input[value='6']")
                page.click("#q-next")  # the unanswered one is pointed out
                page.wait_for_selector("fieldset.item.missing[data-item=expectability]")
                page.check("fieldset[data-item=expectability] input[value='6']")
                page.wait_for_selector("fieldset[data-item=expectability] .saved.shown")
            else:
                answer_questionnaire(page)
            page.click("#q-next")
            page.wait_for_selector("#q-title:has-text('Interacting with this robot again')")
            answer_questionnaire(page)
            page.click("#q-next")
            page.wait_for_selector("#q-title:has-text('How would you describe the robot?')")
            if robot == 1:
                screenshot(page, "study-questionnaire.png", tmp_path, full_page=True)
            answer_questionnaire(page)
            page.click("#q-next")
        page.wait_for_selector("body[data-screen=done]")
        # The admin view: progress, and the export.
        page.goto(studio.url + "admin?token=tok")
        page.wait_for_selector("#people tr[data-code=P07]")
        assert "yes" in page.inner_text("#people tr[data-code=P07]")
        screenshot(page, "study-admin.png", tmp_path)
    finally:
        studio.stop()
    with sqlite3.connect(db) as connection:
        answers = dict(((q, c, i), v) for q, c, i, v in connection.execute("SELECT questionnaire, condition, item, value FROM answers"))
        order = connection.execute("SELECT conditions FROM participants").fetchone()[0]
    assert len(answers) == 4 + 1 + 4 * (3 + 3 + 16)
    second = eval(order)[1]  # noqa: S307 - a JSON list of condition names
    assert [answers[("transparency", second, i)] for i in ("legibility", "predictability", "expectability")] == ["6", "6", "6"]
