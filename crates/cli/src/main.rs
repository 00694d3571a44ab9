//! `lhgeo`: the command-line face of the lhgeo core.
fn main() {
    eprintln!("lhgeo: commands are not implemented yet");
    std::process::exit(2);
}
