//! Entry point of the web app (wasm32 only).

#[cfg(target_arch = "wasm32")]
fn main() {
    yew::Renderer::<lhgeo_app::ui::App>::new().render();
}

#[cfg(not(target_arch = "wasm32"))]
fn main() {
    eprintln!(
        "the lhgeo web app runs in the browser; build and serve it with trunk (see README.md)"
    );
}
