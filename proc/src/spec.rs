//! What to start: [`Spec`], and what becomes of a child's output ([`Output`]).

use std::ffi::OsString;
use std::path::PathBuf;

use crate::Signal;

/// Where a forwarded line goes: this process's stdout or stderr.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Forward {
    /// This process's stdout.
    Stdout,
    /// This process's stderr.
    Stderr,
}

/// What becomes of a child's stdout or stderr.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Output {
    /// The child writes to this process's own stream.
    Inherit,
    /// Discarded.
    Null,
    /// Written to this file (created, or truncated).
    File(PathBuf),
    /// Piped and read line by line (see [`crate::Lines`]): forwarded whole with the process's
    /// name (`[name] line`) when `forward` says where, kept for the caller when `keep`. READY is
    /// seen only on a stdout read this way.
    Lines {
        /// Where each line is written, if anywhere.
        forward: Option<Forward>,
        /// Keep every line (for [`crate::Lines::all`] and the waits on a line).
        keep: bool,
    },
}

impl Output {
    /// Lines kept for the caller, not forwarded.
    pub fn keep() -> Output {
        Output::Lines {
            forward: None,
            keep: true,
        }
    }

    /// Lines forwarded to `to` with the name, not kept (a long run keeps no memory of them).
    pub fn forward(to: Forward) -> Output {
        Output::Lines {
            forward: Some(to),
            keep: false,
        }
    }
}

/// What to start. Built with [`Spec::new`] and its setters; stdin is `/dev/null`, stdout and
/// stderr are inherited, and both switches are off unless set.
#[derive(Clone, Debug)]
pub struct Spec {
    /// Short name, in forwarded lines (`[name] ...`) and errors.
    pub name: String,
    /// The executable.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<OsString>,
    /// Variables added to the inherited environment.
    pub env: Vec<(OsString, OsString)>,
    /// Give the child a pipe on stdin (kept open until [`crate::Process::close_stdin`] or the
    /// end) instead of `/dev/null`.
    pub stdin_piped: bool,
    /// The child's stdout.
    pub stdout: Output,
    /// The child's stderr.
    pub stderr: Output,
    /// Start the child in a process group of its own (`process_group(0)`), so a terminal's
    /// Ctrl-C, which goes to the foreground group, reaches only the starter, which then stops its
    /// children in its own order. Off by default.
    pub own_process_group: bool,
    /// Have the kernel send the child this signal when the starter dies
    /// (`PR_SET_PDEATHSIG`, set between fork and exec), so no child outlives a killed starter.
    /// The kernel sends it when the *thread* that spawned the child ends, so spawn from a thread
    /// that lives as long as the children (the launcher's main thread). `SIGTERM` lets the child
    /// stop cleanly (the loop commands zero). Off (`None`) by default.
    pub parent_death_signal: Option<Signal>,
}

impl Spec {
    /// `program` under `name`, no arguments, stdin `/dev/null`, stdout and stderr inherited.
    pub fn new(name: impl Into<String>, program: impl Into<PathBuf>) -> Spec {
        Spec {
            name: name.into(),
            program: program.into(),
            args: Vec::new(),
            env: Vec::new(),
            stdin_piped: false,
            stdout: Output::Inherit,
            stderr: Output::Inherit,
            own_process_group: false,
            parent_death_signal: None,
        }
    }

    /// Adds an argument.
    pub fn arg(mut self, arg: impl Into<OsString>) -> Spec {
        self.args.push(arg.into());
        self
    }

    /// Adds arguments.
    pub fn args<I, S>(mut self, args: I) -> Spec
    where
        I: IntoIterator<Item = S>,
        S: Into<OsString>,
    {
        self.args.extend(args.into_iter().map(Into::into));
        self
    }

    /// Sets an environment variable for the child.
    pub fn env(mut self, key: impl Into<OsString>, value: impl Into<OsString>) -> Spec {
        self.env.push((key.into(), value.into()));
        self
    }

    /// A pipe on the child's stdin (see [`Spec::stdin_piped`]).
    pub fn stdin_piped(mut self) -> Spec {
        self.stdin_piped = true;
        self
    }

    /// What becomes of the child's stdout.
    pub fn stdout(mut self, output: Output) -> Spec {
        self.stdout = output;
        self
    }

    /// What becomes of the child's stderr.
    pub fn stderr(mut self, output: Output) -> Spec {
        self.stderr = output;
        self
    }

    /// See [`Spec::own_process_group`].
    pub fn own_process_group(mut self, on: bool) -> Spec {
        self.own_process_group = on;
        self
    }

    /// See [`Spec::parent_death_signal`].
    pub fn parent_death_signal(mut self, signal: Option<Signal>) -> Spec {
        self.parent_death_signal = signal;
        self
    }
}
