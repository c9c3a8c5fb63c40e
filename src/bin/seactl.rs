fn main() {
    eprintln!("seactl: not built yet");
    std::process::exit(1);
}
