//! What the command line writes to the terminal: report lines on stdout
//! ([`say!`]), notes on stderr ([`note`]), and both as the library's
//! [`fvr::Log`] ([`Console`]).

/// Writes a line to stdout, ignoring a closed pipe (`fvr info x | head` must not panic).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($arg)*);
    }};
}
pub(crate) use say;

/// A note on stderr.
pub(crate) fn note(msg: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr().lock(), "fvr: note: {msg}");
}

/// The library's report on stdout and its notes on stderr, as the other
/// commands write theirs.
pub(crate) struct Console;

impl fvr::Log for Console {
    fn line(&mut self, text: &str) {
        say!("{text}");
    }

    fn note(&mut self, text: &str) {
        note(text);
    }
}
