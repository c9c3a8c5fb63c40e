fn main() {
    eprintln!("sead: not built yet");
    std::process::exit(1);
}
