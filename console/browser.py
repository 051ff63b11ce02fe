"""The console's page in a headless chromium, driven through selenium (Debian's ``chromium`` and
``chromium-driver``; selenium is in the test extra): what the browser tests and ``vfish bench latency
--console`` open the page with. Imported only by them."""

from __future__ import annotations

import shutil
import tempfile

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run", "--window-size=1400,1200")


def chromium_paths() -> tuple[str | None, str | None]:
    """(the chromium binary, its chromedriver), or None where either is not installed."""
    return (shutil.which("chromium") or shutil.which("chromium-browser"), shutil.which("chromedriver"))


class Browser:
    """A headless chromium with a fresh profile; ``driver`` is the selenium WebDriver. Close it."""

    def __init__(self):
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service

        binary, driver = chromium_paths()
        self.profile = tempfile.mkdtemp(prefix="vfish-chromium-")
        options = webdriver.ChromeOptions()
        options.binary_location = binary
        for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={self.profile}"):
            options.add_argument(flag)
        self.driver = webdriver.Chrome(service=Service(driver), options=options)

    def close(self) -> None:
        try:
            self.driver.quit()
        finally:
            shutil.rmtree(self.profile, ignore_errors=True)
