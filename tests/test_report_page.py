"""The report page: every metrics table, figure, video and recording of a folder, linked
relatively; every link resolves, every image decodes, and (when Chromium is installed) the
page opens in headless Chromium with every image and video loaded."""

import json
import shutil
import subprocess
import tempfile
import threading
from functools import partial
from html.parser import HTMLParser
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from afc_mj.report.page import write_report  # noqa: E402
from afc_mj.run.commands import simulate_case  # noqa: E402

CHROMIUM = next((p for p in (shutil.which("chromium"), shutil.which("chromium-browser"),
                             shutil.which("google-chrome")) if p), None)


def _png(path: Path, k: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0, 1], [0, k])
    fig.savefig(path, dpi=50)
    plt.close(fig)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A run folder as `afc-mj run example1 --video` leaves it, in miniature."""
    root = tmp_path_factory.mktemp("out")
    ex = root / "example1"
    rec = simulate_case("case2", duration=0.05)
    rec.save(ex / "case2.npz")
    (ex / "metrics.md").write_text("| example | case | rms_err_q1 |\n|---|---|---|\n"
                                   "| example1 | case2 | 0.001 |\n")
    (ex / "metrics.csv").write_text("example,case,rms_err_q1\nexample1,case2,0.001\n")
    (root / "metrics.md").write_text("| example | case |\n|---|---|\n| example1 | case2 |\n")
    _png(ex / "figures" / "fig5a_membership_q1.png", 1)
    _png(ex / "figures" / "fig5c q1 #2.png", 2)  # a name that needs quoting in a URL
    (ex / "figures" / ".fig5x.png.tmp").write_text("partial")  # a temporary file: skipped
    try:
        from afc_mj.render import RenderError, render_folder

        render_folder(ex, fps=40, width=160, height=120)
    except (ImportError, RenderError):
        pass  # no [video] extra or no OpenGL: the page lists no video
    write_report(root)
    return root


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links: list[tuple[str, str]] = []

    def handle_starttag(self, tag, attrs):
        for key, value in attrs:
            if key in ("src", "href"):
                self.links.append((tag, value))


def _links(folder: Path) -> list[tuple[str, str]]:
    p = _Links()
    p.feed((folder / "index.html").read_text())
    return p.links


def test_every_link_resolves_and_every_figure_decodes(folder):
    links = _links(folder)
    assert links
    for tag, link in links:
        assert not link.startswith(("/", "file:", "http")), f"not relative: {link}"
        target = folder / unquote(link)
        assert target.is_file(), f"<{tag}> {link} does not exist"
        if tag == "img":
            assert mpimg.imread(target).size > 0
    linked = {unquote(v) for _, v in links}
    for pattern in ("*.png", "*.mp4", "*.npz", "metrics.md", "metrics.csv"):
        for f in folder.rglob(pattern):
            rel = f.relative_to(folder).as_posix()
            if not f.name.startswith("."):
                assert rel in linked, f"{rel} is not on the page"
    assert not any(".fig5x" in v for v in linked)


def test_markdown_report_lists_the_same(folder):
    md = (folder / "report.md").read_text()
    assert "| example1 | case2 | 0.001 |" in md  # the metrics table itself
    assert "![fig5a_membership_q1](example1/figures/fig5a_membership_q1.png)" in md
    assert "example1/figures/fig5c%20q1%20%232.png" in md
    assert "[example1/case2.npz](example1/case2.npz)" in md
    html = (folder / "index.html").read_text()
    assert html.count("<table>") == 2 and "<td>0.001</td>" in html


def test_missing_folder_is_an_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a folder"):
        write_report(tmp_path / "nope")


_HARNESS = """<!DOCTYPE html><html><body><iframe id="f" src="index.html" width="1200" height="800">
</iframe><pre id="result">pending</pre><script>
const f = document.getElementById("f");
f.onload = async () => {
  const d = f.contentDocument;
  const imgs = [...d.images];
  await Promise.all(imgs.map(i => i.decode().catch(() => null)));
  const vids = [...d.querySelectorAll("video")];
  await Promise.all(vids.map(v => v.readyState >= 1 ? null : new Promise(r => {
    v.addEventListener("loadedmetadata", r); v.addEventListener("error", r);
    v.load(); setTimeout(r, 8000); })));
  const result = {
    imgs: imgs.length, vids: vids.length,
    badImgs: imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.getAttribute("src")),
    badVids: vids.filter(v => v.readyState < 1 || v.error).map(v => v.getAttribute("src")),
    videoSize: vids.map(v => [v.videoWidth, v.videoHeight]),
  };
  document.getElementById("result").textContent = "RESULT" + JSON.stringify(result) + "END";
};
</script></body></html>
"""


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium is not installed")
def test_page_opens_in_headless_chromium_with_everything_loaded(folder):
    (folder / "_check.html").write_text(_HARNESS)
    handler = partial(SimpleHTTPRequestHandler, directory=str(folder))
    handler.log_message = lambda *a, **k: None
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        with tempfile.TemporaryDirectory() as profile:
            done = subprocess.run(
                [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", f"--user-data-dir={profile}", "--virtual-time-budget=15000",
                 "--dump-dom", f"http://127.0.0.1:{server.server_port}/_check.html"],
                capture_output=True, text=True, timeout=120)
    finally:
        server.shutdown()
        (folder / "_check.html").unlink()
    out = done.stdout
    assert "RESULT" in out, f"the page did not finish loading: {done.stderr[-2000:]}"
    result = json.loads(out.split("RESULT", 1)[1].split("END", 1)[0])
    expected_imgs = len([p for p in folder.rglob("*.png") if not p.name.startswith(".")])
    assert result["imgs"] == expected_imgs and not result["badImgs"], result
    assert result["vids"] == len(list(folder.rglob("*.mp4"))) and not result["badVids"], result
    for w, h in result["videoSize"]:
        assert (w, h) == (160, 120)


# --------------------------------------------------------------------------- figures


@pytest.fixture
def captured(monkeypatch):
    """The matplotlib figures the plotting functions save, kept open for inspection."""
    from afc_mj.report import plotting

    figs = []

    def keep(fig, path):
        figs.append(fig)
        return path

    monkeypatch.setattr(plotting, "_save", keep)
    yield figs
    for f in figs:
        plt.close(f)


def test_series_scale_ignores_the_start_up_and_every_axis_has_a_unit(captured, tmp_path):
    from afc_mj.report import plotting
    from afc_mj.run.recording import Recording

    t = np.arange(0, 3.0, 1e-3)
    ref = np.sin(t)
    y = ref + 1e-3 * np.cos(t)
    y[:50] = 40.0  # a start-up spike
    meta = {"plant": {"joints": ["q1"], "free": ["q1"]}}
    rec = Recording({"t": t, "q": y[:, None], "q_ref": ref[:, None]}, meta)
    plotting.series([rec], ["run"], "q_free", 0, "q1 (rad)", "title", tmp_path / "x.png",
                    desired=("q_ref", 0), error_label="|q1 - q1d| (rad)")
    (fig,) = captured
    main, start, err = fig.axes[:3]
    assert main.get_ylim()[1] < 2.0 and start.get_ylim()[1] > 40.0  # spike in its own panel
    assert "y-scale from t > 0.5 s" in main.get_title()
    assert err.get_yscale() == "log" and err.get_ylabel() == "|q1 - q1d| (rad)"
    for ax in (main, start, err):
        assert ax.get_xlabel() == "t (s)"
    assert not any(ax.get_legend() for ax in fig.axes) and fig.legends  # legend outside the axes


@pytest.fixture(scope="module")
def wheel_runs():
    """0.3 s wheel runs of Case 7 with the fuzzy and the PD law."""
    from dataclasses import replace

    from afc_mj import paper

    base = paper.case("case7_fuzzy").controller
    return {law: simulate_case("case7_fuzzy", duration=0.3, controller=replace(base, law=law))
            for law in ("fuzzy", "pd")}


def test_plant_figures_use_the_recording_labels_and_units(captured, wheel_runs, tmp_path):
    from afc_mj.report.plant_figures import comparison, figures

    figures(wheel_runs["fuzzy"], "fuzzy", tmp_path)
    ylabels = [f.axes[0].get_ylabel() for f in captured]
    assert ylabels[:4] == ["theta (rad)", "phi (rad)", "tau1 (N m)", "tau2 (N m)"]
    assert ylabels[4:6] == ["lambda wheel/ground x (N)", "lambda wheel/ground y (N)"]
    captured.clear()
    files = comparison(wheel_runs, tmp_path)
    assert files[0].name == "compare_theta.png"
    assert [line.get_label() for line in captured[0].axes[0].get_lines()] == ["desired", "fuzzy", "pd"]
    with pytest.raises(ValueError, match="several plants"):
        comparison({"a": wheel_runs["fuzzy"], "b": simulate_case("case2", duration=0.05)}, tmp_path)
