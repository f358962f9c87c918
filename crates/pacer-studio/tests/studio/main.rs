//! The studio's tests, in one binary: the API on the router itself (`tower::ServiceExt::
//! oneshot`), and the page in a real headless Chromium driven over WebDriver.

mod api;
mod browser;
mod browser_fixes;
mod browser_layout;
mod common;
mod security;
