//! A fast path for parsing a cycle message as a [`CycleView`]: one pass over the JSON that
//! reads the fields the summary needs and skips the others without converting their numbers.
//!
//! It defines no layout of its own: the field names are [`CycleView`]'s, enums and the timing go
//! through their serde `Deserialize`, and anything it does not expect (escapes in a key, a
//! missing field, a value of another shape, more features than the schema allows) returns
//! `None`, so the caller falls back to serde, which refuses what is wrong with the field's name.
//! A test checks it against serde on every kind of record.

use crate::record::Timing;
use crate::view::{CycleView, Letters, Points, MAX_N};
use serde::de::value::{BorrowedStrDeserializer, Error as DeError};
use serde::Deserialize;

struct P<'a> {
    b: &'a [u8],
    i: usize,
}

impl<'a> P<'a> {
    #[inline]
    fn ws(&mut self) {
        while self.i < self.b.len() && matches!(self.b[self.i], b' ' | b'\n' | b'\r' | b'\t') {
            self.i += 1;
        }
    }

    #[inline]
    fn peek(&mut self) -> Option<u8> {
        self.ws();
        self.b.get(self.i).copied()
    }

    #[inline]
    fn eat(&mut self, c: u8) -> Option<()> {
        (self.peek()? == c).then(|| self.i += 1)
    }

    /// A string without escapes (keys, enum names, feature letters).
    #[inline]
    fn plain_str(&mut self) -> Option<&'a str> {
        self.eat(b'"')?;
        let s = self.i;
        while self.i < self.b.len() {
            match self.b[self.i] {
                b'"' => {
                    let out = std::str::from_utf8(&self.b[s..self.i]).ok()?;
                    self.i += 1;
                    return Some(out);
                }
                b'\\' => return None,
                _ => self.i += 1,
            }
        }
        None
    }

    #[inline]
    fn null(&mut self) -> bool {
        if self.peek() == Some(b'n') && self.b[self.i..].starts_with(b"null") {
            self.i += 4;
            true
        } else {
            false
        }
    }

    #[inline]
    fn number_slice(&mut self) -> Option<&'a str> {
        self.ws();
        let s = self.i;
        while self.i < self.b.len()
            && matches!(
                self.b[self.i],
                b'0'..=b'9' | b'-' | b'+' | b'.' | b'e' | b'E'
            )
        {
            self.i += 1;
        }
        if self.i == s {
            return None;
        }
        // SAFETY: every byte of the slice is one of the ASCII characters matched above.
        Some(unsafe { std::str::from_utf8_unchecked(&self.b[s..self.i]) })
    }

    /// A key (ASCII, no escapes) as bytes.
    #[inline]
    fn key(&mut self) -> Option<&'a [u8]> {
        self.eat(b'"')?;
        let s = self.i;
        let n = self.b[s..].iter().position(|c| *c == b'"' || *c == b'\\')?;
        if self.b[s + n] != b'"' {
            return None;
        }
        self.i = s + n + 1;
        Some(&self.b[s..s + n])
    }

    #[inline]
    fn f64(&mut self) -> Option<f64> {
        self.number_slice()?.parse().ok()
    }

    #[inline]
    fn u64(&mut self) -> Option<u64> {
        self.number_slice()?.parse().ok()
    }

    fn opt_f64(&mut self) -> Option<Option<f64>> {
        if self.null() {
            Some(None)
        } else {
            self.f64().map(Some)
        }
    }

    fn arr<const N: usize>(&mut self) -> Option<[f64; N]> {
        self.eat(b'[')?;
        let mut a = [0.0; N];
        for (k, x) in a.iter_mut().enumerate() {
            if k > 0 {
                self.eat(b',')?;
            }
            *x = self.f64()?;
        }
        self.eat(b']')?;
        Some(a)
    }

    /// Skips any JSON value (no conversion).
    fn skip(&mut self) -> Option<()> {
        match self.peek()? {
            b'"' => {
                self.i += 1;
                while self.i < self.b.len() {
                    match self.b[self.i] {
                        b'\\' => self.i += 2,
                        b'"' => {
                            self.i += 1;
                            return Some(());
                        }
                        _ => self.i += 1,
                    }
                }
                None
            }
            b'[' | b'{' => {
                let mut depth = 0usize;
                loop {
                    // jump to the next bracket or quote
                    let n = self.b[self.i..].iter().position(|c| SPECIAL[*c as usize])?;
                    self.i += n;
                    match self.b[self.i] {
                        b'[' | b'{' => depth += 1,
                        b']' | b'}' => {
                            depth -= 1;
                            if depth == 0 {
                                self.i += 1;
                                return Some(());
                            }
                        }
                        _ => {
                            self.skip()?; // a string
                            continue;
                        }
                    }
                    self.i += 1;
                }
            }
            _ => {
                // number, true, false, null
                let s = self.i;
                while self.i < self.b.len() && !matches!(self.b[self.i], b',' | b'}' | b']') {
                    self.i += 1;
                }
                (self.i > s).then_some(())
            }
        }
    }

    /// A point object: `{"u": .., "v": ..}` (keys in any order, others skipped) or `{}`;
    /// `None` for anything else (serde decides).
    fn point(&mut self) -> Option<Option<[f64; 2]>> {
        self.eat(b'{')?;
        if self.peek()? == b'}' {
            self.i += 1;
            return Some(None);
        }
        let (mut u, mut v) = (None, None);
        loop {
            let key = self.key()?;
            self.eat(b':')?;
            match key {
                b"u" => u = Some(self.f64()?),
                b"v" => v = Some(self.f64()?),
                _ => self.skip()?,
            }
            match self.peek()? {
                b',' => self.i += 1,
                b'}' => {
                    self.i += 1;
                    break;
                }
                _ => return None,
            }
        }
        Some(Some([u?, v?]))
    }

    /// A `Timing` object with exactly its four fields, in any order; else `None` (serde).
    fn timing(&mut self) -> Option<Timing> {
        self.eat(b'{')?;
        let (mut late, mut period, mut compute, mut miss) = (None, None, None, None);
        loop {
            let key = self.key()?;
            self.eat(b':')?;
            match key {
                b"late_ns" => late = Some(self.number_slice()?.parse::<i64>().ok()?),
                b"period_ns" => period = Some(self.u64()?),
                b"compute_ns" => compute = Some(self.u64()?),
                b"miss" => {
                    self.ws();
                    miss = Some(if self.b[self.i..].starts_with(b"true") {
                        self.i += 4;
                        true
                    } else if self.b[self.i..].starts_with(b"false") {
                        self.i += 5;
                        false
                    } else {
                        return None;
                    })
                }
                _ => return None,
            }
            match self.peek()? {
                b',' => self.i += 1,
                b'}' => {
                    self.i += 1;
                    break;
                }
                _ => return None,
            }
        }
        Some(Timing {
            late_ns: late?,
            period_ns: period?,
            compute_ns: compute?,
            miss: miss?,
        })
    }
}

/// Brackets and quotes: what skipping a container must look at.
static SPECIAL: [bool; 256] = {
    let mut t = [false; 256];
    t[b'[' as usize] = true;
    t[b']' as usize] = true;
    t[b'{' as usize] = true;
    t[b'}' as usize] = true;
    t[b'"' as usize] = true;
    t
};

fn enum_of<'a, T: Deserialize<'a>>(s: &'a str) -> Option<T> {
    T::deserialize(BorrowedStrDeserializer::<DeError>::new(s)).ok()
}

/// The fast parse (see the module docs); `None`: use serde.
pub fn parse(b: &[u8]) -> Option<CycleView> {
    let mut p = P { b, i: 0 };
    p.eat(b'{')?;
    let (mut cycle, mut t_s, mut mode, mut fault, mut law) = (None, None, None, None, None);
    let mut clearance = None;
    let (mut fs, mut s_px, mut err, mut tu, mut q, mut flags, mut timing) =
        (None, None, None, None, None, None, None);
    if p.peek()? == b'}' {
        return None;
    }
    loop {
        let key = p.key()?;
        p.eat(b':')?;
        match key {
            b"cycle" => cycle = Some(p.u64()?),
            b"t_s" => t_s = Some(p.f64()?),
            b"mode" => mode = Some(enum_of(p.plain_str()?)?),
            b"fault" => {
                fault = Some(if p.null() {
                    None
                } else {
                    Some(enum_of(p.plain_str()?)?)
                })
            }
            b"law" => law = Some(enum_of(p.plain_str()?)?),
            b"fs" => {
                let s = p.plain_str()?;
                if s.len() > MAX_N {
                    return None; // over the schema's limit: serde names it
                }
                let mut l = Letters::default();
                for (i, c) in s.bytes().take(MAX_N).enumerate() {
                    l.c[i] = c;
                    l.n = i + 1;
                }
                fs = Some(l);
            }
            b"s_px" => {
                let mut pts = Points::default();
                p.eat(b'[')?;
                if p.peek()? == b']' {
                    p.i += 1;
                } else {
                    loop {
                        let x = match p.peek()? {
                            b'{' => p.point()?,
                            b'[' => Some(p.arr::<2>()?),
                            _ if p.null() => None,
                            _ => return None,
                        };
                        if pts.n == MAX_N {
                            return None; // over the schema's limit: serde names it
                        }
                        pts.p[pts.n] = x;
                        pts.n += 1;
                        match p.peek()? {
                            b',' => p.i += 1,
                            b']' => {
                                p.i += 1;
                                break;
                            }
                            _ => return None,
                        }
                    }
                }
                s_px = Some(pts);
            }
            b"err_max_px" => err = Some(p.opt_f64()?),
            b"clearance_m" => clearance = p.opt_f64()?,
            b"twist_unrealised" => tu = Some(p.arr::<6>()?),
            b"q" => q = Some(if p.null() { None } else { Some(p.arr::<5>()?) }),
            b"plant_flags" => flags = Some(u32::try_from(p.u64()?).ok()?),
            b"timing" => timing = Some(if p.null() { None } else { Some(p.timing()?) }),
            _ => p.skip()?,
        }
        match p.peek()? {
            b',' => p.i += 1,
            b'}' => break,
            _ => return None,
        }
    }
    Some(CycleView {
        cycle: cycle?,
        t_s: t_s?,
        mode: mode?,
        // omitted when absent: fault and timing from record version 2, err_max_px and q from 3
        fault: fault.unwrap_or(None),
        law: law?,
        fs: fs?,
        s_px: s_px?,
        err_max_px: err.unwrap_or(None),
        twist_unrealised: tu?,
        q: q.unwrap_or(None),
        plant_flags: flags?,
        clearance_m: clearance, // omitted when holding, and before this field existed
        timing: timing.unwrap_or(None),
    })
}
