// Link the host-target no_std binary without Rust's std runtime: the C start files call our
// `main`, and libc provides the few symbols libcore references (memcpy, memset, …).
fn main() {
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        println!("cargo:rustc-link-arg-bins=-lc");
    }
}
