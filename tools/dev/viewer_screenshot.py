"""PNG screenshot of an HTML voxel viewer page in headless Chromium.

Opens the page of :func:`sscp_plugin.visualization.write_html_viewer` from
``file://``, waits until it has drawn (``document.body.dataset.ready``) and
saves the window; WebGL runs on SwiftShader, so no GPU is needed. The
README's viewer screenshot is made with it; tests/test_visualization/
test_html_viewer.py drives the browser with the same options.

Usage::

    python tools/dev/viewer_screenshot.py VIEWER.html OUT.png [--frame I]
"""
import argparse
import os
import os.path as osp
import shutil
import sys
from pathlib import Path

#: Chromium flags: headless, container-safe, software WebGL (SwiftShader).
CHROME_ARGS = ('--headless=new', '--no-sandbox', '--disable-dev-shm-usage',
               '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
               '--window-size=1000,800')
#: Where Debian's / Ubuntu's chromium packages put the browser.
CHROME_NAMES = ('chromium', 'chromium-browser', 'google-chrome')


def find_browser():
    """``(chromium, chromedriver)`` paths; either is None when not found."""
    chrome = next((p for p in map(shutil.which, CHROME_NAMES) if p), None)
    return chrome, shutil.which('chromedriver')


def chrome_driver():
    """A headless Chromium selenium driver with the browser console logged.

    Returns:
        selenium.webdriver.Chrome: The driver (call ``quit()`` when done).

    Raises:
        RuntimeError: chromium or chromedriver is not on ``PATH``.
        ImportError: selenium is not installed.
    """
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
    chrome, driver = find_browser()
    if chrome is None or driver is None:
        raise RuntimeError(f'need chromium and chromedriver on PATH (found '
                           f'{chrome}, {driver}); apt-get install chromium '
                           'chromium-driver')
    options = Options()
    options.binary_location = chrome
    for arg in CHROME_ARGS:
        options.add_argument(arg)
    options.set_capability('goog:loggingPrefs', {'browser': 'ALL'})
    return webdriver.Chrome(service=Service(driver), options=options)


def open_viewer(driver, html: str, timeout: float = 30.0) -> None:
    """Load the viewer page ``html`` and wait until its first plot is drawn.
    """
    from selenium.webdriver.support.ui import WebDriverWait
    driver.get(Path(osp.abspath(html)).as_uri())
    WebDriverWait(driver, timeout).until(lambda d: d.execute_script(
        'return document.body.dataset.ready') == '1')


def screenshot(driver,
               html: str,
               out: str,
               frame: int = 0,
               timeout: float = 30.0,
               layers=None) -> str:
    """Save a PNG of the viewer page ``html`` (at ``frame``, with the
    ``layers`` ``{name: on}`` switched) to ``out``."""
    from selenium.webdriver.support.ui import WebDriverWait
    open_viewer(driver, html, timeout)
    for name, value in (layers or {}).items():
        before = int(
            driver.execute_script('return document.body.dataset.drawn || 0'))
        driver.execute_script(
            'window.sscpViewer.setLayer(arguments[0], '
            'arguments[1])', name, bool(value))
        WebDriverWait(driver, timeout).until(lambda d: int(
            d.execute_script('return document.body.dataset.drawn || 0')) >
                                             before)
    if frame:
        driver.execute_script('window.sscpViewer.setFrame(arguments[0])',
                              int(frame))
        WebDriverWait(driver, timeout).until(
            lambda d: d.execute_script('return document.body.dataset.frame') ==
            str(d.execute_script('return window.sscpViewer.frame')))
    os.makedirs(osp.dirname(osp.abspath(out)), exist_ok=True)
    if not driver.save_screenshot(out):
        raise RuntimeError(f'{out}: the browser returned no screenshot')
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('html', help='viewer page (write_html_viewer)')
    parser.add_argument('out', help='PNG to write')
    parser.add_argument('--frame', type=int, default=0, help='frame index')
    parser.add_argument('--timeout', type=float, default=60.0)
    parser.add_argument(
        '--show', nargs='+', default=[], metavar='LAYER', help='layers on')
    parser.add_argument(
        '--hide', nargs='+', default=[], metavar='LAYER', help='layers off')
    args = parser.parse_args(argv)
    if not osp.isfile(args.html):
        parser.error(f'{args.html}: no such file')
    driver = chrome_driver()
    try:
        layers = dict({n: False
                       for n in args.hide}, **{n: True
                                               for n in args.show})
        screenshot(driver, args.html, args.out, args.frame, args.timeout,
                   layers)
    finally:
        driver.quit()
    print(args.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())
