"""One static, self-contained HTML page of the results: every study's text, its figures and its videos.

    python -m experiments.site --out site/          # site/index.html, nothing else needed to open it
    python -m experiments.site --out site/ --screenshot experiments/results/site/screenshot.png

The page is ``experiments/results/README.md`` (the claims table) and then each study's README and tables,
every PNG under ``experiments/results/`` embedded where its study is, and every GIF or MP4 (the videos of
the pretrained policies). Images and videos are inlined as data URIs, so the one file is the whole site. A
script on the page checks that every image decoded and every video can play, and writes the verdict in
``<body data-check=...>`` (what ``tests/test_site.py`` reads from headless Chromium).
"""

from __future__ import annotations

import argparse
import base64
import html
import pathlib
import re
import shutil
import subprocess

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results"
MEDIA = {".png": "image/png", ".gif": "image/gif", ".mp4": "video/mp4"}

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; vertical-align: top; }
th { background: #f2f2f2; }
code { background: #f4f4f4; padding: 0 0.2em; }
pre { background: #f4f4f4; padding: 0.6em; overflow-x: auto; }
img, video { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
figure { margin: 1em 0; }
figcaption { font-size: 0.8em; color: #555; }
section { border-top: 2px solid #888; margin-top: 2.5em; }
"""

# Every image decoded and every video able to play, or the names of those that are not.
CHECK = """
window.addEventListener("load", async () => {
  const bad = [];
  for (const img of document.images) {
    if (!img.complete || img.naturalWidth === 0) bad.push(img.alt);
  }
  const videos = [...document.querySelectorAll("video")];
  await Promise.all(videos.map(v => v.readyState >= 2 ? null : new Promise(done => {
    v.addEventListener("loadeddata", done, { once: true });
    v.addEventListener("error", done, { once: true });
    setTimeout(done, 4000);
  })));
  for (const v of videos) if (v.readyState < 2) bad.push(v.title);
  document.body.dataset.check = bad.length ? "broken: " + bad.join(", ") :
    `ok ${document.images.length} images ${videos.length} videos`;
});
"""


def _inline(text: str) -> str:
    """Markdown's inline marks in already escaped text: code, bold, links (to their text, with the target where it
    is a web address or another file of the results)."""
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    text = re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", text)

    def link(m):
        label, target = m.group(1), m.group(2)
        if target.startswith(("http://", "https://")):
            return f'<a href="{target}">{label}</a>'
        return f'{label} <span title="{target}">&#8599;</span>'

    return re.sub(r"\[([^\]]+)\]\(([^)]+)\)", link, text)


def markdown(md: str) -> str:
    """The Markdown this repository's results use: headings, paragraphs, lists, tables, code blocks."""
    out, para, lines = [], [], md.splitlines()

    def flush():
        if para:
            out.append(f"<p>{_inline(html.escape(' '.join(para), quote=False))}</p>")
            para.clear()

    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("```"):
            flush()
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            out.append(f"<pre>{html.escape(chr(10).join(lines[i + 1 : j]))}</pre>")
            i = j + 1
            continue
        if line.startswith("|"):
            flush()
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                cells = [c.strip() for c in lines[i].strip().strip("|").split("|")]
                if not all(re.fullmatch(r":?-+:?", c) for c in cells):
                    rows.append(cells)
                i += 1
            head, body = rows[0], rows[1:]
            cell = lambda c, tag: f"<{tag}>{_inline(html.escape(c, quote=False))}</{tag}>"  # noqa: E731
            out.append(
                "<table><tr>"
                + "".join(cell(c, "th") for c in head)
                + "</tr>"
                + "".join("<tr>" + "".join(cell(c, "td") for c in r) + "</tr>" for r in body)
                + "</table>"
            )
            continue
        m = re.match(r"(#{1,6}) (.*)", line)
        if m:
            flush()
            level = min(len(m.group(1)) + 1, 6)  # the page's own title is the one h1
            out.append(f"<h{level}>{_inline(html.escape(m.group(2), quote=False))}</h{level}>")
        elif re.match(r"\s*- ", line):
            flush()
            items = []
            while i < len(lines) and (re.match(r"\s*- ", lines[i]) or (lines[i].startswith("  ") and items)):
                if re.match(r"\s*- ", lines[i]):
                    items.append(re.sub(r"^\s*- ", "", lines[i]))
                else:
                    items[-1] += " " + lines[i].strip()
                i += 1
            out.append("<ul>" + "".join(f"<li>{_inline(html.escape(t, quote=False))}</li>" for t in items) + "</ul>")
            continue
        elif line.strip():
            para.append(line.strip())
        else:
            flush()
        i += 1
    flush()
    return "\n".join(out)


def _media(path: pathlib.Path, results: pathlib.Path) -> str:
    kind = MEDIA[path.suffix.lower()]
    data = base64.b64encode(path.read_bytes()).decode()
    name = html.escape(str(path.relative_to(results)))
    if kind.startswith("video"):
        body = f'<video controls muted loop title="{name}" src="data:{kind};base64,{data}"></video>'
    else:
        body = f'<img alt="{name}" src="data:{kind};base64,{data}">'
    return f"<figure>{body}<figcaption>{name}</figcaption></figure>"


def _study(folder: pathlib.Path, results: pathlib.Path) -> str:
    """A study's text (its README, then its other Markdown files) and every image and video under it."""
    texts = sorted(folder.rglob("*.md"), key=lambda p: (p.name != "README.md", str(p)))
    parts = [f'<section id="{folder.name}"><h2>{html.escape(folder.name)}/</h2>']
    for md in texts:
        if md.name != "README.md":
            parts.append(f"<h3>{html.escape(str(md.relative_to(folder)))}</h3>")
        parts.append(markdown(md.read_text()))
    media = sorted(p for p in folder.rglob("*") if p.suffix.lower() in MEDIA)
    parts += [_media(p, results) for p in media]
    return "\n".join(parts) + "</section>"


def build(out: pathlib.Path, results: pathlib.Path = RESULTS) -> pathlib.Path:
    """Write ``out/index.html``; returns its path."""
    studies = sorted(p for p in results.iterdir() if p.is_dir())
    nav = " · ".join(f'<a href="#{p.name}">{html.escape(p.name)}</a>' for p in studies)
    page = (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'><title>netm-jax results</title>"
        f"<style>{STYLE}</style></head><body><h1>netm-jax: results against the paper</h1>"
        f"<p>{nav}</p>{markdown((results / 'README.md').read_text())}"
        + "".join(_study(p, results) for p in studies)
        + f"<script>{CHECK}</script></body></html>"
    )
    out.mkdir(parents=True, exist_ok=True)
    path = out / "index.html"
    path.write_text(page)
    return path


def chromium() -> str | None:
    """Debian's headless Chromium, where it is installed (``apt-get install chromium``)."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def open_headless(page: pathlib.Path, screenshot: pathlib.Path | None = None, width: int = 1200, height: int = 2400):
    """(the page's DOM after its scripts ran, Chromium's log of the page's console): the page as a browser
    shows it, headless; with ``screenshot`` a PNG of its top ``height`` pixels too."""
    base = [
        chromium(),
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--allow-file-access-from-files",
        "--virtual-time-budget=8000",
        "--enable-logging=stderr",
        "--v=0",
        f"--window-size={width},{height}",
    ]
    url = page.resolve().as_uri()
    dom = subprocess.run([*base, "--dump-dom", url], capture_output=True, text=True, timeout=120)
    if screenshot is not None:
        screenshot.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run([*base, f"--screenshot={screenshot.resolve()}", url], capture_output=True, timeout=120)
    console = [line for line in dom.stderr.splitlines() if "CONSOLE" in line]
    return dom.stdout, console


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="site", help="folder for index.html (default: site)")
    p.add_argument("--screenshot", help="also save a PNG of the page as headless Chromium shows it")
    args = p.parse_args()
    page = build(pathlib.Path(args.out))
    print(f"wrote {page} ({page.stat().st_size / 2**20:.1f} MiB)")
    if args.screenshot:
        if chromium() is None:
            raise SystemExit("--screenshot needs Chromium: apt-get install chromium")
        dom, console = open_headless(page, pathlib.Path(args.screenshot))
        check = re.search(r'data-check="([^"]*)"', dom)
        print(f"wrote {args.screenshot}; the page's own check: {check.group(1) if check else 'did not run'}")
        for line in console:
            print(line)


if __name__ == "__main__":
    main()
