//! `lhgeo-bindgen <in.wasm> <out-dir> <out-name>`: the wasm-bindgen step of
//! the page's build (scripts/build.mjs), for the `web` target without
//! TypeScript — what trunk asks wasm-bindgen-cli for. It calls wasm-bindgen's
//! own library (the same code the CLI runs), which compiles in a fraction of
//! the CLI's time: the CLI also carries a test runner with an HTTP stack.
//! `lhgeo-bindgen --version` prints the library version, which must equal the
//! wasm-bindgen in the project's Cargo.lock.

use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.as_slice() {
        [flag] if flag == "--version" => {
            println!("lhgeo-bindgen {}", wasm_bindgen_shared::version());
            ExitCode::SUCCESS
        }
        [input, out_dir, out_name] => {
            let mut b = wasm_bindgen_cli_support::Bindgen::new();
            let run = b
                .web(true)
                .map(|b| {
                    // The library's defaults are the CLI's except this one: the
                    // worker's JS finds its .wasm by the default path.
                    b.input_path(input).out_name(out_name).typescript(false).omit_default_module_path(false)
                })
                .and_then(|b| b.generate(out_dir));
            match run {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("lhgeo-bindgen: {input}: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        _ => {
            eprintln!("usage: lhgeo-bindgen <in.wasm> <out-dir> <out-name> | --version");
            ExitCode::from(2)
        }
    }
}
