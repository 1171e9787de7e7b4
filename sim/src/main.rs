fn main() {
    eprintln!("moca-sim: not yet implemented");
    std::process::exit(2);
}
