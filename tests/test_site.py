"""The results page: built from a results tree, opened in headless Chromium (Debian's `chromium`, which .ci/run
installs), every image and video loaded, no console errors, a screenshot that is not blank."""

import re

import numpy as np
import pytest

from experiments import site

pytestmark = pytest.mark.skipif(site.chromium() is None, reason="needs Chromium: apt-get install chromium")


def _png(tmp_path, name, colour):
    from PIL import Image

    path = tmp_path / name
    Image.fromarray(np.full((40, 60, 3), colour, np.uint8)).save(path)
    return path


def test_markdown_renders_the_results_forms():
    page = site.markdown(
        "# T\n\ntext `code` **bold** [a](b.md)\n\n| x | y |\n|---|---|\n| 1 | 2 |\n\n- one\n  more\n- two"
    )
    assert "<h2>T</h2>" in page and "<code>code</code>" in page and "<strong>bold</strong>" in page
    assert "<table><tr><th>x</th><th>y</th></tr><tr><td>1</td><td>2</td></tr></table>" in page
    assert "<ul><li>one more</li><li>two</li></ul>" in page and "a <span" in page


def test_the_page_opens_with_every_image_and_no_console_error(tmp_path):
    results = tmp_path / "results"
    (results / "study").mkdir(parents=True)
    (results / "README.md").write_text("# Results\n\n| claim | verdict |\n|---|---|\n| A > B | confirmed |\n")
    (results / "study" / "README.md").write_text("# A study\n\nIts text.\n")
    _png(results / "study", "figure.png", (200, 30, 30))
    from PIL import Image

    Image.fromarray(np.full((20, 20, 3), 90, np.uint8)).save(results / "study" / "clip.gif")
    page = site.build(tmp_path / "site", results)
    dom, console = site.open_headless(page, tmp_path / "shot.png", height=800)
    assert re.search(r'data-check="ok 2 images 0 videos"', dom), dom[-500:]
    assert console == [], console
    from PIL import Image

    shot = np.asarray(Image.open(tmp_path / "shot.png").convert("RGB"))
    assert shot.shape[:2] == (800, 1200) and shot.std() > 10

    # A broken image is reported by name.
    (results / "study" / "bad.png").write_bytes(b"not a png")
    dom, _ = site.open_headless(site.build(tmp_path / "site2", results))
    assert 'data-check="broken: study/bad.png"' in dom


def test_the_committed_results_build_into_one_page(tmp_path):
    page = site.build(tmp_path)
    text = page.read_text()
    assert text.count("<section") == sum(1 for p in site.RESULTS.iterdir() if p.is_dir())
    assert "The paper's claims" in text and 'src="data:image/png;base64,' in text
