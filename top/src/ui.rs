//! One screen of `onav top`, laid out for 80 x 24: the channels, the loop's timing and the
//! law side by side, the processes.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Padding, Paragraph, Row, Table};
use ratatui::Frame;

use crate::model::Snapshot;

/// Microseconds, one decimal.
fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

/// Draws `snap` over the whole frame.
pub fn render(frame: &mut Frame<'_>, snap: &Snapshot) {
    let [title, channels, middle, processes] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(2 + 1 + snap.channels.len() as u16),
        Constraint::Length(6),
        Constraint::Min(3),
    ])
    .areas(frame.area());
    let launcher = match (snap.launcher_pid, snap.health_age_s) {
        (Some(pid), Some(age)) => format!("launcher pid {pid} ({age:.1} s ago)"),
        _ => "no launcher seen".to_owned(),
    };
    frame.render_widget(
        Paragraph::new(Line::from(vec![
            Span::styled("onav top", Style::new().add_modifier(Modifier::BOLD)),
            Span::raw(format!("  prefix {}  {launcher}  q quits", snap.prefix)),
        ])),
        title,
    );
    render_channels(frame, channels, snap);
    let [timing, law] =
        Layout::horizontal([Constraint::Percentage(45), Constraint::Percentage(55)]).areas(middle);
    render_timing(frame, timing, snap);
    render_law(frame, law, snap);
    render_processes(frame, processes, snap);
}

fn render_channels(frame: &mut Frame<'_>, area: Rect, snap: &Snapshot) {
    let header = Row::new(["channel", "rate Hz", "msgs", "seq gaps", "drops"])
        .style(Style::new().add_modifier(Modifier::BOLD));
    let rows = snap.channels.iter().map(|c| {
        Row::new([
            c.topic.to_owned(),
            format!("{:.0}", c.rate_hz),
            c.received.to_string(),
            c.gaps.to_string(),
            c.drops.map_or("-".to_owned(), |d| format!("{d} (loop)")),
        ])
    });
    let widths = [
        Constraint::Length(22),
        Constraint::Length(8),
        Constraint::Length(9),
        Constraint::Length(9),
        Constraint::Min(10),
    ];
    frame.render_widget(
        Table::new(rows, widths).header(header).block(
            Block::new()
                .borders(Borders::ALL)
                .padding(Padding::horizontal(1))
                .title(" channels "),
        ),
        area,
    );
}

fn render_timing(frame: &mut Frame<'_>, area: Rect, snap: &Snapshot) {
    let f = &snap.loop_figures;
    let late = match f.lateness_ns {
        Some((p50, p99, max)) => vec![
            Line::raw(format!("p50 {} us  p99 {} us", us(p50), us(p99))),
            Line::raw(format!("max {} us", us(max))),
        ],
        None => vec![Line::raw("no tick in the last 10 s"), Line::raw("")],
    };
    let mut lines = vec![Line::raw(format!("lateness over 10 s ({} ticks)", f.ticks))];
    lines.extend(late);
    lines.push(Line::raw(format!(
        "overruns {}  rate {:.0} Hz",
        f.overruns.map_or("-".to_owned(), |o| o.to_string()),
        f.rate_hz
    )));
    frame.render_widget(
        Paragraph::new(lines).block(
            Block::new()
                .borders(Borders::ALL)
                .padding(Padding::horizontal(1))
                .title(" loop "),
        ),
        area,
    );
}

fn render_law(frame: &mut Frame<'_>, area: Rect, snap: &Snapshot) {
    let l = &snap.law;
    let num = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:+.3}"));
    let lines = vec![
        Line::from(vec![
            Span::raw("mode "),
            Span::styled(l.mode.clone(), Style::new().add_modifier(Modifier::BOLD)),
        ]),
        Line::raw(format!("watchdog {}", l.watchdog)),
        Line::raw(format!("z {}  u {}", num(l.z), num(l.u))),
        Line::raw(format!("focal {}", l.focal)),
    ];
    frame.render_widget(
        Paragraph::new(lines).block(
            Block::new()
                .borders(Borders::ALL)
                .padding(Padding::horizontal(1))
                .title(" law "),
        ),
        area,
    );
}

fn render_processes(frame: &mut Frame<'_>, area: Rect, snap: &Snapshot) {
    let header = Row::new(["process", "state", "pid", "restarts", "exit", "for s"])
        .style(Style::new().add_modifier(Modifier::BOLD));
    let rows = snap.processes.iter().map(|p| {
        Row::new([
            p.name.clone(),
            p.state.clone(),
            if p.pid == 0 {
                "-".to_owned()
            } else {
                p.pid.to_string()
            },
            p.restarts.to_string(),
            if p.exit_code < 0 {
                "-".to_owned()
            } else {
                p.exit_code.to_string()
            },
            format!("{:.1}", p.for_s),
        ])
    });
    let widths = [
        Constraint::Length(10),
        Constraint::Length(11),
        Constraint::Length(8),
        Constraint::Length(9),
        Constraint::Length(5),
        Constraint::Min(6),
    ];
    frame.render_widget(
        Table::new(rows, widths).header(header).block(
            Block::new()
                .borders(Borders::ALL)
                .padding(Padding::horizontal(1))
                .title(" processes (as the launcher sees them) "),
        ),
        area,
    );
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;
    use crate::model::{ChannelRow, LawFigures, LoopFigures, ProcessRow, TOPICS};
    use ratatui::backend::TestBackend;
    use ratatui::Terminal;

    #[test]
    fn a_full_screen_fits_80_by_24() {
        let snap = Snapshot {
            prefix: "onav_".into(),
            channels: TOPICS
                .iter()
                .map(|t| ChannelRow {
                    topic: t,
                    rate_hz: 100.0,
                    received: 12345,
                    gaps: 0,
                    drops: Some(0),
                })
                .collect(),
            loop_figures: LoopFigures {
                ticks: 1000,
                lateness_ns: Some((55_700, 94_000, 869_900)),
                overruns: Some(2),
                rate_hz: 100.0,
            },
            law: LawFigures {
                mode: "run".into(),
                watchdog: "ok".into(),
                z: Some(0.25),
                u: Some(4.5),
                focal: "h1 (id 1) chi 3.20 m".into(),
            },
            processes: ["logger", "view", "loop", "ingest", "sim", "drive"]
                .iter()
                .map(|n| ProcessRow {
                    name: (*n).into(),
                    state: "running".into(),
                    pid: 123456,
                    restarts: 0,
                    exit_code: -1,
                    for_s: 12.3,
                })
                .collect(),
            launcher_pid: Some(99),
            health_age_s: Some(0.4),
        };
        let mut terminal = Terminal::new(TestBackend::new(80, 24)).unwrap();
        terminal.draw(|f| render(f, &snap)).unwrap();
        let text: String = terminal
            .backend()
            .buffer()
            .content()
            .chunks(80)
            .map(|row| row.iter().map(|c| c.symbol()).collect::<String>() + "\n")
            .collect();
        for want in [
            "/onav/control/timing",
            "p99 94.0 us",
            "max 869.9 us",
            "mode run",
            "focal h1",
            "drive",
            "overruns 2",
        ] {
            assert!(text.contains(want), "{want:?} missing:\n{text}");
        }
    }
}
