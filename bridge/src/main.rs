fn main() {
    eprintln!("moca: not yet implemented");
    std::process::exit(2);
}
