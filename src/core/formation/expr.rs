//! Formation expressions: one `x` or `y` text parsed into a tree with its
//! names resolved once, folded where it does not depend on `t`, `i` or `n`,
//! and run as a short postfix program.
//!
//! The grammar, from the loosest binding to the tightest:
//!
//! * infix `a max b`, `a min b`, `y atan2 x` (also written `max(a, b)`);
//! * `+`, then `-`, then `*`, then `/`, each level left to right;
//! * a sign, `-a` or `+a`;
//! * `a ^ b`, right to left (`2^3^2` is 2^9; `-2^2` is -4, as in Python);
//! * numbers, names and calls (`sin(a)`: a function takes its argument in
//!   brackets), and `( ... )`.
//!
//! `-` binding before `+`, and `/` before `*`, gives the same number as
//! left to right up to rounding (`a + b - c` is `a + (b - c)`, `a*b/c` is
//! `a*(b/c)`), and the rounding of the exmex parser these files were
//! written and checked against: every shipped and generated formation
//! keeps its values to the bit (tested). exmex itself is not used: both of
//! its evaluators re-associate some texts with literal numbers in them
//! (`t/0.25/1/sin(7)` as `t/0.25/(1/sin(7))`, `sqrt(t + 1 + 2)` as
//! `t + sqrt(3)`), and its fast one copies its operand list at every
//! evaluation.
//!
//! Folding a subtree that does not depend on `t` or `i` computes the same
//! operations on the same values once instead of at every sample, so an
//! expression built for a vehicle count gives the general one's values to
//! the bit, by construction.

use std::collections::BTreeMap;
use std::sync::Arc;

/// A function of one argument, with the standard library's definition.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Fun {
    Neg,
    Abs,
    Signum,
    Sin,
    Cos,
    Tan,
    Asin,
    Acos,
    Atan,
    Sinh,
    Cosh,
    Tanh,
    Asinh,
    Acosh,
    Atanh,
    Floor,
    Round,
    Ceil,
    Trunc,
    Fract,
    Exp,
    Sqrt,
    Cbrt,
    Ln,
    Log2,
    Log10,
}

const FUNS: [(&str, Fun); 26] = [
    ("abs", Fun::Abs),
    ("signum", Fun::Signum),
    ("sin", Fun::Sin),
    ("cos", Fun::Cos),
    ("tan", Fun::Tan),
    ("asin", Fun::Asin),
    ("acos", Fun::Acos),
    ("atan", Fun::Atan),
    ("sinh", Fun::Sinh),
    ("cosh", Fun::Cosh),
    ("tanh", Fun::Tanh),
    ("asinh", Fun::Asinh),
    ("acosh", Fun::Acosh),
    ("atanh", Fun::Atanh),
    ("floor", Fun::Floor),
    ("round", Fun::Round),
    ("ceil", Fun::Ceil),
    ("trunc", Fun::Trunc),
    ("fract", Fun::Fract),
    ("exp", Fun::Exp),
    ("sqrt", Fun::Sqrt),
    ("cbrt", Fun::Cbrt),
    ("ln", Fun::Ln),
    ("log", Fun::Ln),
    ("log2", Fun::Log2),
    ("log10", Fun::Log10),
];

impl Fun {
    #[inline]
    fn apply(self, a: f64) -> f64 {
        match self {
            Fun::Neg => -a,
            Fun::Abs => a.abs(),
            Fun::Signum => a.signum(),
            Fun::Sin => a.sin(),
            Fun::Cos => a.cos(),
            Fun::Tan => a.tan(),
            Fun::Asin => a.asin(),
            Fun::Acos => a.acos(),
            Fun::Atan => a.atan(),
            Fun::Sinh => a.sinh(),
            Fun::Cosh => a.cosh(),
            Fun::Tanh => a.tanh(),
            Fun::Asinh => a.asinh(),
            Fun::Acosh => a.acosh(),
            Fun::Atanh => a.atanh(),
            Fun::Floor => a.floor(),
            Fun::Round => a.round(),
            Fun::Ceil => a.ceil(),
            Fun::Trunc => a.trunc(),
            Fun::Fract => a.fract(),
            Fun::Exp => a.exp(),
            Fun::Sqrt => a.sqrt(),
            Fun::Cbrt => a.cbrt(),
            Fun::Ln => a.ln(),
            Fun::Log2 => a.log2(),
            Fun::Log10 => a.log10(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Bin {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Min,
    Max,
    Atan2,
}

/// The infix words, all at the loosest level.
const WORDS: [(&str, Bin); 3] = [("max", Bin::Max), ("min", Bin::Min), ("atan2", Bin::Atan2)];

impl Bin {
    #[inline]
    fn apply(self, a: f64, b: f64) -> f64 {
        match self {
            Bin::Add => a + b,
            Bin::Sub => a - b,
            Bin::Mul => a * b,
            Bin::Div => a / b,
            Bin::Pow => a.powf(b),
            Bin::Min => a.min(b),
            Bin::Max => a.max(b),
            Bin::Atan2 => a.atan2(b),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Node {
    Num(f64),
    T,
    I,
    N,
    Un(Fun, Box<Node>),
    Bin(Bin, Box<Node>, Box<Node>),
}

impl Node {
    /// The tree with `n` written in where given and every subtree of
    /// numbers only computed.
    fn fold(&self, n: Option<f64>) -> Node {
        match self {
            Node::N => n.map_or(Node::N, Node::Num),
            Node::Un(f, a) => match a.fold(n) {
                Node::Num(v) => Node::Num(f.apply(v)),
                a => Node::Un(*f, Box::new(a)),
            },
            Node::Bin(b, l, r) => match (l.fold(n), r.fold(n)) {
                (Node::Num(x), Node::Num(y)) => Node::Num(b.apply(x, y)),
                (l, r) => Node::Bin(*b, Box::new(l), Box::new(r)),
            },
            leaf => leaf.clone(),
        }
    }

    /// The tree evaluated directly (for a program too deep for its stack).
    fn eval(&self, t: f64, i: f64, n: f64) -> f64 {
        match self {
            Node::Num(v) => *v,
            Node::T => t,
            Node::I => i,
            Node::N => n,
            Node::Un(f, a) => f.apply(a.eval(t, i, n)),
            Node::Bin(b, l, r) => b.apply(l.eval(t, i, n), r.eval(t, i, n)),
        }
    }

    #[cfg(test)]
    fn uses(&self, leaf: &Node) -> bool {
        match self {
            Node::Un(_, a) => a.uses(leaf),
            Node::Bin(_, l, r) => l.uses(leaf) || r.uses(leaf),
            other => other == leaf,
        }
    }
}

/// One step of a postfix program.
#[derive(Debug, Clone, Copy)]
enum Op {
    Push(f64),
    T,
    I,
    N,
    Un(Fun),
    /// The top two values.
    Bin(Bin),
    /// The top value, then a number.
    BinK(Bin, f64),
    /// A number, then the top value.
    KBin(Bin, f64),
}

/// Values a program may hold at once; deeper texts run as trees.
const STACK: usize = 24;

#[derive(Debug, Clone)]
struct Program {
    ops: Vec<Op>,
    /// False: too deep for `STACK`.
    fits: bool,
}

impl Program {
    fn of(tree: &Node) -> Program {
        fn emit(node: &Node, ops: &mut Vec<Op>) {
            match node {
                Node::Num(v) => ops.push(Op::Push(*v)),
                Node::T => ops.push(Op::T),
                Node::I => ops.push(Op::I),
                Node::N => ops.push(Op::N),
                Node::Un(f, a) => {
                    emit(a, ops);
                    ops.push(Op::Un(*f));
                }
                Node::Bin(b, l, r) => match (&**l, &**r) {
                    (_, Node::Num(k)) => {
                        emit(l, ops);
                        ops.push(Op::BinK(*b, *k));
                    }
                    (Node::Num(k), _) => {
                        emit(r, ops);
                        ops.push(Op::KBin(*b, *k));
                    }
                    _ => {
                        emit(l, ops);
                        emit(r, ops);
                        ops.push(Op::Bin(*b));
                    }
                },
            }
        }
        let mut ops = vec![];
        emit(tree, &mut ops);
        let (mut depth, mut deepest) = (0usize, 0usize);
        for op in &ops {
            match op {
                Op::Push(_) | Op::T | Op::I | Op::N => depth += 1,
                Op::Bin(_) => depth -= 1,
                _ => {}
            }
            deepest = deepest.max(depth);
        }
        Program {
            ops,
            fits: deepest <= STACK,
        }
    }

    #[inline]
    fn run(&self, t: f64, i: f64, n: f64) -> f64 {
        let mut st = [0.0f64; STACK];
        // The number of values held; every program leaves one.
        let mut sp = 0usize;
        for op in &self.ops {
            match *op {
                Op::Push(v) => {
                    st[sp] = v;
                    sp += 1;
                }
                Op::T => {
                    st[sp] = t;
                    sp += 1;
                }
                Op::I => {
                    st[sp] = i;
                    sp += 1;
                }
                Op::N => {
                    st[sp] = n;
                    sp += 1;
                }
                Op::Un(f) => st[sp - 1] = f.apply(st[sp - 1]),
                Op::Bin(b) => {
                    sp -= 1;
                    st[sp - 1] = b.apply(st[sp - 1], st[sp]);
                }
                Op::BinK(b, k) => st[sp - 1] = b.apply(st[sp - 1], k),
                Op::KBin(b, k) => st[sp - 1] = b.apply(k, st[sp - 1]),
            }
        }
        st[0]
    }
}

/// A parsed expression with its names resolved once, at load time.
#[derive(Clone)]
pub(super) struct Expr {
    pub(super) src: String,
    /// The general tree: constants written in, `n` free.
    tree: Arc<Node>,
    /// The tree for `count` vehicles, folded (the general tree itself
    /// when there is no count).
    folded: Arc<Node>,
    program: Program,
    /// The count written into the expression, if one is.
    pub(super) count: Option<usize>,
}

impl std::fmt::Debug for Expr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.src)
    }
}

impl Expr {
    /// The text with `constants` (and `pi`, `tau`, ...) written in.
    pub(super) fn compile(src: &str, constants: &BTreeMap<String, f64>) -> Result<Expr, String> {
        let tree = Parser::new(src, constants).parse()?;
        Ok(Expr::built(src.to_string(), Arc::new(tree), None))
    }

    fn built(src: String, tree: Arc<Node>, count: Option<usize>) -> Expr {
        // The parser folded the general tree already; only `n` is new.
        let folded = match count {
            Some(n) => Arc::new(tree.fold(Some(n as f64))),
            None => tree.clone(),
        };
        Expr {
            src,
            program: Program::of(&folded),
            folded,
            tree,
            count,
        }
    }

    /// The same expression for `n` vehicles, with `n` written in, so what
    /// does not depend on `t` or `i` is computed once (a 250-slot
    /// figure-eight then evaluates in about 60% of the time).
    pub(super) fn for_count(&self, n: usize) -> Expr {
        Expr::built(self.src.clone(), self.tree.clone(), Some(n))
    }

    /// Whether the expression, as built, still reads `n`.
    #[cfg(test)]
    fn reads_n(&self) -> bool {
        self.folded.uses(&Node::N)
    }

    pub(super) fn eval(&self, t: f64, i: usize, n: usize) -> f64 {
        debug_assert!(
            self.count.is_none_or(|c| c == n),
            "`{}` built for {:?} vehicles, evaluated for {n}",
            self.src,
            self.count
        );
        if self.program.fits {
            self.program.run(t, i as f64, n as f64)
        } else {
            self.folded.eval(t, i as f64, n as f64)
        }
    }
}

/// A recursive-descent parser over the text's characters.
struct Parser<'a> {
    src: &'a str,
    chars: Vec<(usize, char)>,
    at: usize,
    constants: &'a BTreeMap<String, f64>,
    /// Brackets, calls and signs open here: bounded, so that no text can
    /// exhaust the stack of the recursions over its tree.
    nest: usize,
}

/// The binary levels, loosest first.
const LEVELS: usize = 5;

/// The longest text, in characters, and the deepest nesting.
const MAX_CHARS: usize = 4096;
const MAX_NEST: usize = 64;

impl<'a> Parser<'a> {
    fn new(src: &'a str, constants: &'a BTreeMap<String, f64>) -> Parser<'a> {
        Parser {
            src,
            chars: src.char_indices().collect(),
            at: 0,
            constants,
            nest: 0,
        }
    }

    /// `inner` one nesting level deeper.
    fn nested(
        &mut self,
        inner: impl FnOnce(&mut Self) -> Result<Node, String>,
    ) -> Result<Node, String> {
        if self.nest == MAX_NEST {
            return Err(self.error(&format!("nested more than {MAX_NEST} deep")));
        }
        self.nest += 1;
        let e = inner(self);
        self.nest -= 1;
        e
    }

    fn parse(mut self) -> Result<Node, String> {
        if self.src.trim().is_empty() {
            return Err("empty expression".into());
        }
        if self.chars.len() > MAX_CHARS {
            return Err(format!(
                "an expression of {} characters (at most {MAX_CHARS})",
                self.chars.len()
            ));
        }
        let e = self.level(0)?;
        self.skip_space();
        match self.peek() {
            None => Ok(e.fold(None)),
            Some(')') => Err(self.error("a `)` with no `(` before it")),
            Some(_) => Err(self.error("an operator is missing before this")),
        }
    }

    fn error(&self, what: &str) -> String {
        let column = self.chars.get(self.at).map_or(self.src.len(), |c| c.0) + 1;
        format!("cannot parse `{}`: {what} (column {column})", self.src)
    }

    fn peek(&self) -> Option<char> {
        self.chars.get(self.at).map(|c| c.1)
    }

    fn skip_space(&mut self) {
        while self.peek().is_some_and(char::is_whitespace) {
            self.at += 1;
        }
    }

    /// The name starting here (without consuming it), if one does.
    fn word(&self) -> Option<String> {
        let first = self.peek()?;
        if !(first.is_alphabetic() || first == '_') {
            return None;
        }
        let rest = self.chars[self.at..].iter().map(|c| c.1);
        Some(
            rest.take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect(),
        )
    }

    /// The binary operator at this level starting here, and its length.
    fn operator(&self, level: usize) -> Option<(Bin, usize)> {
        if level == 0 {
            let w = self.word()?;
            return WORDS
                .iter()
                .find(|(name, _)| *name == w)
                .map(|(_, b)| (*b, w.chars().count()));
        }
        let want = [' ', '+', '-', '*', '/'][level];
        let op = [Bin::Add, Bin::Add, Bin::Sub, Bin::Mul, Bin::Div][level];
        (self.peek() == Some(want)).then_some((op, 1))
    }

    fn level(&mut self, level: usize) -> Result<Node, String> {
        if level == LEVELS {
            return self.signed();
        }
        let mut left = self.level(level + 1)?;
        loop {
            self.skip_space();
            let Some((op, len)) = self.operator(level) else {
                return Ok(left);
            };
            self.at += len;
            let right = self.level(level + 1)?;
            left = Node::Bin(op, Box::new(left), Box::new(right));
        }
    }

    fn signed(&mut self) -> Result<Node, String> {
        self.skip_space();
        match self.peek() {
            Some('-') => {
                self.at += 1;
                let a = self.nested(Self::signed)?;
                Ok(Node::Un(Fun::Neg, Box::new(a)))
            }
            Some('+') => {
                self.at += 1;
                self.nested(Self::signed)
            }
            _ => self.power(),
        }
    }

    fn power(&mut self) -> Result<Node, String> {
        let base = self.atom()?;
        self.skip_space();
        if self.peek() != Some('^') {
            return Ok(base);
        }
        self.at += 1;
        let exponent = self.nested(Self::signed)?;
        Ok(Node::Bin(Bin::Pow, Box::new(base), Box::new(exponent)))
    }

    fn expect(&mut self, c: char, what: &str) -> Result<(), String> {
        self.skip_space();
        if self.peek() != Some(c) {
            return Err(self.error(what));
        }
        self.at += 1;
        Ok(())
    }

    fn atom(&mut self) -> Result<Node, String> {
        self.skip_space();
        match self.peek() {
            None => Err(self.error("the expression ends where a value should be")),
            Some('(') => {
                self.at += 1;
                let e = self.nested(|p| p.level(0))?;
                self.expect(')', "a `(` is not closed")?;
                Ok(e)
            }
            Some(c) if c.is_ascii_digit() || c == '.' => self.number(),
            Some(_) => match self.word() {
                Some(w) => self.named(w),
                None => Err(self.error("a value should be here")),
            },
        }
    }

    fn number(&mut self) -> Result<Node, String> {
        let start = self.at;
        let digits = |p: &mut Self| {
            while p.peek().is_some_and(|c| c.is_ascii_digit()) {
                p.at += 1;
            }
        };
        digits(self);
        if self.peek() == Some('.') {
            self.at += 1;
            digits(self);
        }
        // An exponent only where digits follow: `2e` stays a number and a name.
        if matches!(self.peek(), Some('e' | 'E')) {
            let sign = matches!(self.chars.get(self.at + 1).map(|c| c.1), Some('+' | '-'));
            let first = self.at + 1 + usize::from(sign);
            if self.chars.get(first).is_some_and(|c| c.1.is_ascii_digit()) {
                self.at = first;
                digits(self);
            }
        }
        let end = self.chars.get(self.at).map_or(self.src.len(), |c| c.0);
        let text = &self.src[self.chars[start].0..end];
        match text.parse::<f64>() {
            Ok(v) => Ok(Node::Num(v)),
            Err(_) => {
                self.at = start;
                Err(self.error(&format!("`{text}` is not a number")))
            }
        }
    }

    fn named(&mut self, w: String) -> Result<Node, String> {
        let start = self.at;
        self.at += w.chars().count();
        self.skip_space();
        if self.peek() == Some('(') {
            self.at += 1;
            if let Some((_, f)) = FUNS.iter().find(|(name, _)| *name == w) {
                let a = self.nested(|p| p.level(0))?;
                self.expect(')', &format!("`{w}(` is not closed"))?;
                return Ok(Node::Un(*f, Box::new(a)));
            }
            if let Some((_, b)) = WORDS.iter().find(|(name, _)| *name == w) {
                let a = self.nested(|p| p.level(0))?;
                self.expect(',', &format!("`{w}(` takes two values, `{w}(a, b)`"))?;
                let c = self.nested(|p| p.level(0))?;
                self.expect(')', &format!("`{w}(` is not closed"))?;
                return Ok(Node::Bin(*b, Box::new(a), Box::new(c)));
            }
            self.at = start;
            return Err(self.error(&format!("`{w}` is not a function")));
        }
        if FUNS.iter().any(|(name, _)| *name == w) {
            self.at = start;
            return Err(self.error(&format!("`{w}` takes its argument in brackets: `{w}(...)`")));
        }
        match w.as_str() {
            "t" => return Ok(Node::T),
            "i" => return Ok(Node::I),
            "n" => return Ok(Node::N),
            _ => {}
        }
        if let Some(v) = self.constants.get(&w) {
            return Ok(Node::Num(*v));
        }
        let builtin = match w.as_str() {
            "pi" | "PI" | "π" => Some(std::f64::consts::PI),
            "tau" | "TAU" | "τ" => Some(std::f64::consts::TAU),
            "e" | "E" => Some(std::f64::consts::E),
            _ => None,
        };
        builtin.map(Node::Num).ok_or_else(|| {
            format!(
                "unknown name `{w}` in `{}` (use t, i, n, pi, tau, e or a key of [constants])",
                self.src
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Formation, FormationSet, Kind, SetName};
    use super::*;

    fn exprs(f: &Formation) -> Vec<&Expr> {
        match &f.kind {
            Kind::Parametric { x, y } => vec![x, y],
            Kind::PerSlot(v) => v.iter().flat_map(|(x, y)| [x, y]).collect(),
            Kind::Keyframes { .. } => vec![],
        }
    }

    fn value(src: &str) -> Result<f64, String> {
        let consts = BTreeMap::from([("c".to_string(), 0.1), ("e".to_string(), 7.0)]);
        Expr::compile(src, &consts).map(|e| e.eval(2.0, 3, 5))
    }

    /// Each expression of `f` against the general one from its text, at
    /// every slot and 40 times over two minutes.
    fn differences(f: &Formation) -> Vec<String> {
        let n = f.vehicles;
        let mut out = vec![];
        for e in exprs(f) {
            let general = Expr::built(e.src.clone(), e.tree.clone(), None);
            for i in 0..n {
                for k in 0..40 {
                    let t = k as f64 * 3.05;
                    let (a, b) = (general.eval(t, i, n), e.eval(t, i, n));
                    if a.to_bits() != b.to_bits() {
                        out.push(format!(
                            "{} n={n} `{}` i={i} t={t}: {a} vs {b}",
                            f.name, e.src
                        ));
                    }
                }
            }
        }
        out
    }

    #[test]
    fn a_count_written_in_gives_the_general_values_to_the_bit() {
        let mut problems = vec![];
        for set in [SetName::Train, SetName::Test] {
            for f in &FormationSet::embedded(set).unwrap().formations {
                problems.extend(differences(f));
            }
        }
        let generated = crate::core::generate::generated_set("gen:all:1000:30");
        for f in &generated.unwrap().unwrap().formations {
            problems.extend(differences(f));
        }
        for f in &FormationSet::embedded(SetName::Swarm).unwrap().formations {
            for n in [f.counts.0.max(2), 5, 16, 61, 250] {
                let g = f.with_vehicles(n).unwrap();
                problems.extend(differences(&g));
                for e in exprs(&g) {
                    if e.count != Some(n) || e.reads_n() {
                        problems.push(format!("{} n={n}: `{}` kept general", f.name, e.src));
                    }
                }
            }
        }
        assert!(problems.is_empty(), "{}", problems.join("\n"));
    }

    #[test]
    fn texts_with_literal_numbers_get_their_written_values() {
        let text = "vehicles = 2\n[parametric]\nx = \"sqrt(t + 1 + 2) + i + t/0.25/1/sin(7)\"\ny = \"3*sin(0.2*t + 1.5 + 0.5)*sin(t*2*PI)\"\n";
        let f = Formation::from_toml_str("f.toml", "f", text).unwrap();
        for k in 0..50 {
            let t = k as f64 * 0.3;
            for i in 0..2 {
                let p = f.position(i, t);
                let x = ((t + 1.0) + 2.0f64).sqrt() + i as f64 + t / 0.25 / 1.0 / 7.0f64.sin();
                let y =
                    3.0 * (0.2 * t + 1.5 + 0.5f64).sin() * (t * 2.0 * std::f64::consts::PI).sin();
                assert_eq!(
                    (p.x.to_bits(), p.y.to_bits()),
                    (x.to_bits(), y.to_bits()),
                    "t={t}"
                );
            }
        }
    }

    #[test]
    fn the_grammar_binds_as_its_comment_says() {
        // t = 2, i = 3, n = 5, c = 0.1; a constant `e` hides Euler's.
        let cases: [(&str, f64); 22] = [
            ("-2^2", -4.0),
            ("2^3^2", 512.0),
            ("2^-1", 0.5),
            ("-t^2 + 1", -3.0),
            ("4 max 2 + 3", 5.0),
            ("1 + 4 min 2", 2.0),
            ("max(1, t) + min(i, n)", 5.0),
            ("10 - 4 - 3", 3.0),
            ("24 / 4 / 3", 2.0),
            ("2 * 3 / 4", 1.5),
            ("8 / 4 * 2", 4.0),
            ("3--t", 5.0),
            ("t*-i", -6.0),
            ("+i", 3.0),
            ("sin(t)^2 + cos(t)^2", 1.0),
            ("2e3 + .5 + 1.", 2001.5),
            ("1.5e-1*n", 0.75),
            ("e", 7.0),
            ("E", std::f64::consts::E),
            ("tau - 2*pi + PI - π", 0.0),
            ("10*c", 1.0),
            ("1 atan2 1", std::f64::consts::FRAC_PI_4),
        ];
        for (src, want) in cases {
            let got = value(src).unwrap();
            assert!(
                (got - want).abs() < 1e-12,
                "`{src}` gives {got}, not {want}"
            );
        }
        // The rounding of the parser the shipped files were checked with.
        let (a, b, c) = (0.1f64, 0.7f64, 0.3f64);
        let e = |s: &str| {
            let consts = BTreeMap::from([("a".into(), a), ("b".into(), b), ("c".into(), c)]);
            Expr::compile(s, &consts).unwrap().eval(0.0, 0, 1).to_bits()
        };
        assert_eq!(e("a + b - c"), (a + (b - c)).to_bits());
        assert_eq!(e("a * b / c"), (a * (b / c)).to_bits());
        assert_eq!(e("a - b + c"), ((a - b) + c).to_bits());
    }

    #[test]
    fn a_bad_text_is_refused_with_what_and_where() {
        let cases = [
            ("", "empty expression"),
            ("  ", "empty expression"),
            ("sin t", "`sin` takes its argument in brackets"),
            ("(t + 1", "a `(` is not closed (column 7)"),
            ("t + 1)", "a `)` with no `(` before it (column 6)"),
            ("t t", "an operator is missing before this (column 3)"),
            ("t +", "the expression ends where a value should be"),
            ("r(1)", "`r` is not a function (column 1)"),
            ("foo + 1", "unknown name `foo`"),
            ("max(1)", "`max(` takes two values"),
            ("2..3", "an operator is missing"),
            ("t * # 2", "a value should be here (column 5)"),
            ("sqrt(t", "`sqrt(` is not closed"),
        ];
        for (src, want) in cases {
            let e = value(src).unwrap_err();
            assert!(e.contains(want), "`{src}`: {e}");
        }
        let deep = format!("{}t{}", "(".repeat(65), ")".repeat(65));
        assert!(value(&deep)
            .unwrap_err()
            .contains("nested more than 64 deep"));
        let signs = format!("{}t", "-".repeat(100));
        assert!(value(&signs)
            .unwrap_err()
            .contains("nested more than 64 deep"));
        let long = format!("t{}", "+1".repeat(3000));
        assert!(value(&long).unwrap_err().contains("at most 4096"));
    }

    #[test]
    fn every_cut_of_a_text_parses_or_is_refused_and_deep_programs_run_as_trees() {
        let text = "(5 max (c*n/(2*π))) * cos(2*pi*i/n + (0.2 min (2/(5 max -c^2e0))))*t) - .5e";
        for (k, _) in text.char_indices() {
            for cut in [&text[..k], &text[k..]] {
                let _ = value(cut);
            }
        }
        // A long chain stays shallow; brackets nested to the right deepen it.
        let chain = format!("t{}", "+i".repeat(1000));
        assert_eq!(value(&chain).unwrap(), 3002.0);
        let right = format!("{}t{}", "i+(".repeat(40), ")".repeat(40));
        let e = Expr::compile(&right, &BTreeMap::new()).unwrap();
        assert!(!e.program.fits);
        assert_eq!(e.eval(2.0, 3, 5), 122.0);
    }
}
