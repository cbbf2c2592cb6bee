//! How the workspace's errors print. A variant's message says what failed, in this crate's
//! words; the error it wraps is its `source()`, never repeated in the message. So each cause
//! prints once: `anyhow`'s `{:#}` walks the chain at the command line, and [`ErrorChain`] does
//! the same where one line must hold all of it (a log line, a failure written to a report).

use core::error::Error;
use core::fmt;

/// Displays an error and its sources, outermost first, joined by `": "`. Allocates nothing.
#[derive(Clone, Copy)]
pub struct ErrorChain<'a>(pub &'a dyn Error);

impl fmt::Display for ErrorChain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)?;
        let mut cause = self.0.source();
        while let Some(e) = cause {
            write!(f, ": {e}")?;
            cause = e.source();
        }
        Ok(())
    }
}

impl fmt::Debug for ErrorChain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Leaf;
    impl fmt::Display for Leaf {
        fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("leaf")
        }
    }
    impl Error for Leaf {}

    #[derive(Debug)]
    struct Outer(Leaf);
    impl fmt::Display for Outer {
        fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("outer")
        }
    }
    impl Error for Outer {
        fn source(&self) -> Option<&(dyn Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn chain_prints_each_cause_once_outermost_first() {
        use core::fmt::Write;
        let mut s = heapless::String::<32>::new();
        write!(s, "{}", ErrorChain(&Outer(Leaf))).unwrap();
        assert_eq!(s.as_str(), "outer: leaf");
        s.clear();
        write!(s, "{}", ErrorChain(&Leaf)).unwrap();
        assert_eq!(s.as_str(), "leaf");
    }
}
