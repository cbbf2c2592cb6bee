// The no_std example links without Rust's std runtime: the C start files call its `main`,
// and libc provides the few symbols libcore references (memcpy, memset, …).
fn main() {
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        println!("cargo:rustc-link-arg-examples=-lc");
    }
}
