-- mc_fix_pkg: fixed-point primitives on integer codes, the VHDL third of mc_fix.
--
-- The same functions, with the same names, argument order and integer
-- encodings of the modes, exist in Python (firmware_model/mc_fix.py, the
-- reference semantics) and in C (dsp_c/include/mc_fix.h); the cross-check
-- tests prove the three equal (cocotb_tests/test_mc_fix.py for this one).
--
-- A format (S, I, F) has S sign bits (0 or 1), I integer bits and F
-- fractional bits; its width is S + I + F and code c means the value
-- c * 2**-F.  A code is a std_logic_vector of exactly that width, two's
-- complement when S = 1 and unsigned when S = 0 (as in en_cl_fix).
--
-- Scaling and overflow (identical paragraph in all three languages):
--     Every primitive first computes its exact result in a full-precision
--     format (``mc_fix_*_fmt``), then resizes it to ``r_fmt``: the dropped
--     fractional bits are rounded by ``rnd`` (FLOOR toward -inf, ZERO toward
--     zero, HALF_UP ties toward +inf, HALF_EVEN ties to even), then values
--     outside ``r_fmt`` are saturated (SAT) or wrapped to its width (WRAP).
--     Rounding and overflow are always passed explicitly, never defaulted.
--     The full-precision intermediate of every call, and ``r_fmt``, must fit
--     63 bits (sign included); this is checked from the formats alone, so a call that
--     passes the check never overflows int64, for any input codes.  Input
--     codes must be valid codes of their formats.
--
-- VHDL notes:
--   * The 63-bit budget is checked by assertions (severity failure) on the
--     formats, mirroring Python's FixBudgetError; in synthesis the formats are
--     constants, so the checks cost nothing.  Code vectors are thus at most 63
--     bits wide.  Internally an unsigned code is carried as a signed value one
--     bit wider, and rounding needs one carry bit more, so temporaries reach
--     64..65 bits (never more than the budget + 2, whatever the shift); this
--     is why the arithmetic uses numeric_std and not VHDL integer (32 bits in
--     GHDL).
--   * Right shifts are floor (slicing off low bits of a signed value, i.e.
--     shift_right on signed).  Wrapping keeps the low bits of the exact result;
--     numeric_std resize is used only to widen (sign extension), or to narrow
--     a value known to fit, because resize of a narrower signed keeps the sign
--     bit and is not a wrap.
--   * All functions are synthesisable when the formats and modes are
--     constants (generics, or constants of a generated package).
--   * The products and sums go through mc_fix_smul / mc_fix_sadd /
--     mc_fix_ssub: numeric_std's operators in synthesis, an integer form of
--     the same bits in a simulator (translate_off; GHDL runs numeric_std bit
--     by bit through std_logic gate functions, 3-4x slower for the blocks).
--     mc_fix_sim_c tells the two apart for code that only simulates faster.
--   * Conventions (open-logic): _t types, _c constants, _g generics.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

package mc_fix_pkg is

  -- The widest intermediate any primitive may form, sign bit included.
  constant mc_fix_budget_bits_c : natural := 63;

  -- True in a simulator, false in synthesis (which skips translate_off): code
  -- written only to simulate faster tests it, and synthesis never sees it.
  constant mc_fix_sim_c : boolean := false
    -- pragma translate_off
    or true
    -- pragma translate_on
    ;

  -- Fixed-point format (S, I, F); s is 0 (unsigned) or 1 (signed).
  type mc_fix_fmt_t is record
    s : natural;
    i : integer;
    f : integer;
  end record;

  -- Rounding of dropped fractional bits; positions are the codes shared with
  -- Python and C (FLOOR = 0, ZERO = 1, HALF_UP = 2, HALF_EVEN = 3).
  type mc_fix_rnd_t is (mc_fix_rnd_floor, mc_fix_rnd_zero, mc_fix_rnd_half_up, mc_fix_rnd_half_even);

  -- Overflow handling; positions are the codes shared with Python and C
  -- (WRAP = 0, SAT = 1).
  type mc_fix_ovf_t is (mc_fix_ovf_wrap, mc_fix_ovf_sat);

  -- Integer codes <-> modes (for benches reading vector files, and generics).
  function mc_fix_rnd_from_int(code : natural) return mc_fix_rnd_t;
  function mc_fix_ovf_from_int(code : natural) return mc_fix_ovf_t;
  function mc_fix_rnd_to_int(rnd : mc_fix_rnd_t) return natural;
  function mc_fix_ovf_to_int(ovf : mc_fix_ovf_t) return natural;

  -- Format helpers.
  function mc_fix_fmt(s : natural; i : integer; f : integer) return mc_fix_fmt_t;
  function mc_fix_width(fmt : mc_fix_fmt_t) return natural;
  function mc_fix_fmt_image(fmt : mc_fix_fmt_t) return string;  -- "(s,i,f)"

  -- Full-precision formats (exact results).
  function mc_fix_add_fmt(a_fmt, b_fmt : mc_fix_fmt_t) return mc_fix_fmt_t;
  function mc_fix_sub_fmt(a_fmt, b_fmt : mc_fix_fmt_t) return mc_fix_fmt_t;
  function mc_fix_mult_fmt(a_fmt, b_fmt : mc_fix_fmt_t) return mc_fix_fmt_t;
  function mc_fix_neg_fmt(a_fmt : mc_fix_fmt_t) return mc_fix_fmt_t;
  function mc_fix_abs_fmt(a_fmt : mc_fix_fmt_t) return mc_fix_fmt_t;
  function mc_fix_shift_fmt(a_fmt : mc_fix_fmt_t; n : integer) return mc_fix_fmt_t;

  -- The primitives; each returns a code of r_fmt (width mc_fix_width(r_fmt)).

  -- a converted to r_fmt: rounded by rnd, then ovf.
  function mc_fix_resize(a : std_logic_vector; a_fmt, r_fmt : mc_fix_fmt_t;
                         rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector;

  -- a rounded to r_fmt.f fractional bits; the integer part wraps to r_fmt.
  function mc_fix_round(a : std_logic_vector; a_fmt, r_fmt : mc_fix_fmt_t;
                        rnd : mc_fix_rnd_t) return std_logic_vector;

  -- a limited (SAT) or wrapped (WRAP) to r_fmt; dropped fraction bits floored.
  function mc_fix_saturate(a : std_logic_vector; a_fmt, r_fmt : mc_fix_fmt_t;
                           ovf : mc_fix_ovf_t) return std_logic_vector;

  -- a + b in r_fmt.
  function mc_fix_add(a : std_logic_vector; a_fmt : mc_fix_fmt_t;
                      b : std_logic_vector; b_fmt : mc_fix_fmt_t;
                      r_fmt : mc_fix_fmt_t; rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector;

  -- a - b in r_fmt.
  function mc_fix_sub(a : std_logic_vector; a_fmt : mc_fix_fmt_t;
                      b : std_logic_vector; b_fmt : mc_fix_fmt_t;
                      r_fmt : mc_fix_fmt_t; rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector;

  -- a * b in r_fmt.
  function mc_fix_mult(a : std_logic_vector; a_fmt : mc_fix_fmt_t;
                       b : std_logic_vector; b_fmt : mc_fix_fmt_t;
                       r_fmt : mc_fix_fmt_t; rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector;

  -- -a in r_fmt.
  function mc_fix_neg(a : std_logic_vector; a_fmt, r_fmt : mc_fix_fmt_t;
                      rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector;

  -- |a| in r_fmt.
  function mc_fix_abs(a : std_logic_vector; a_fmt, r_fmt : mc_fix_fmt_t;
                      rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector;

  -- The exact product a b (a'length + b'length bits): numeric_std's "*" for
  -- synthesis (the blocks' multipliers).  A simulator runs an integer form
  -- instead (translate_off), bit-identical, 'X' for any metavalue: numeric_std's
  -- "*" is one ripple add of std_logic per operand bit, which was half of the
  -- current PI's simulated time (perf).  cocotb_tests/test_mc_fix.py proves the
  -- two equal.
  function mc_fix_smul(a, b : signed) return signed;

  -- a + b and a - b, numeric_std's "+" and "-" on signed (max(a'length,
  -- b'length) bits, wrapping) for synthesis; simulated with an integer carry
  -- instead of numeric_std's std_logic gates per bit (translate_off, as
  -- mc_fix_smul; proved equal by the same test).
  function mc_fix_sadd(a, b : signed) return signed;
  function mc_fix_ssub(a, b : signed) return signed;

  -- a * 2**n in r_fmt (n may be negative).
  function mc_fix_shift(a : std_logic_vector; a_fmt : mc_fix_fmt_t; n : integer;
                        r_fmt : mc_fix_fmt_t; rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector;

end package mc_fix_pkg;

package body mc_fix_pkg is

  -- --- modes and formats ----------------------------------------------------

  function mc_fix_rnd_from_int(code : natural) return mc_fix_rnd_t is
  begin
    assert code <= mc_fix_rnd_t'pos(mc_fix_rnd_t'high)
      report "mc_fix_rnd_from_int: unknown rounding code " & integer'image(code) severity failure;
    return mc_fix_rnd_t'val(code);
  end function;

  function mc_fix_ovf_from_int(code : natural) return mc_fix_ovf_t is
  begin
    assert code <= mc_fix_ovf_t'pos(mc_fix_ovf_t'high)
      report "mc_fix_ovf_from_int: unknown overflow code " & integer'image(code) severity failure;
    return mc_fix_ovf_t'val(code);
  end function;

  function mc_fix_rnd_to_int(rnd : mc_fix_rnd_t) return natural is
  begin
    return mc_fix_rnd_t'pos(rnd);
  end function;

  function mc_fix_ovf_to_int(ovf : mc_fix_ovf_t) return natural is
  begin
    return mc_fix_ovf_t'pos(ovf);
  end function;

  function mc_fix_fmt(s : natural; i : integer; f : integer) return mc_fix_fmt_t is
  begin
    return (s => s, i => i, f => f);
  end function;

  function mc_fix_width(fmt : mc_fix_fmt_t) return natural is
  begin
    assert fmt.s <= 1
      report "format " & mc_fix_fmt_image(fmt) & ": sign bits must be 0 or 1" severity failure;
    assert fmt.s + fmt.i + fmt.f >= 1
      report "format " & mc_fix_fmt_image(fmt) & ": width S+I+F must be at least 1" severity failure;
    return fmt.s + fmt.i + fmt.f;
  end function;

  function mc_fix_fmt_image(fmt : mc_fix_fmt_t) return string is
  begin
    return "(" & integer'image(fmt.s) & "," & integer'image(fmt.i) & "," & integer'image(fmt.f) & ")";
  end function;

  function maximum_int(a, b : integer) return integer is
  begin
    if a > b then
      return a;
    end if;
    return b;
  end function;

  function mc_fix_add_fmt(a_fmt, b_fmt : mc_fix_fmt_t) return mc_fix_fmt_t is
  begin
    return (s => maximum_int(a_fmt.s, b_fmt.s), i => maximum_int(a_fmt.i, b_fmt.i) + 1,
            f => maximum_int(a_fmt.f, b_fmt.f));
  end function;

  function mc_fix_sub_fmt(a_fmt, b_fmt : mc_fix_fmt_t) return mc_fix_fmt_t is
  begin
    return (s => 1, i => maximum_int(a_fmt.i, b_fmt.i) + 1, f => maximum_int(a_fmt.f, b_fmt.f));
  end function;

  function mc_fix_mult_fmt(a_fmt, b_fmt : mc_fix_fmt_t) return mc_fix_fmt_t is
    variable both_signed_v : natural := 0;  -- the extra bit: min * min > 0
  begin
    if a_fmt.s = 1 and b_fmt.s = 1 then
      both_signed_v := 1;
    end if;
    return (s => maximum_int(a_fmt.s, b_fmt.s), i => a_fmt.i + b_fmt.i + both_signed_v,
            f => a_fmt.f + b_fmt.f);
  end function;

  function mc_fix_neg_fmt(a_fmt : mc_fix_fmt_t) return mc_fix_fmt_t is
  begin
    return (s => 1, i => a_fmt.i + a_fmt.s, f => a_fmt.f);
  end function;

  function mc_fix_abs_fmt(a_fmt : mc_fix_fmt_t) return mc_fix_fmt_t is
  begin
    return (s => a_fmt.s, i => a_fmt.i + a_fmt.s, f => a_fmt.f);
  end function;

  function mc_fix_shift_fmt(a_fmt : mc_fix_fmt_t; n : integer) return mc_fix_fmt_t is
  begin
    return (s => a_fmt.s, i => a_fmt.i + n, f => a_fmt.f - n);
  end function;

  -- --- helpers ---------------------------------------------------------------

  -- The budget check of mc_fix.py (_check_budget), as an assertion.
  procedure check_budget(fmt : mc_fix_fmt_t; op : string) is
  begin
    assert mc_fix_width(fmt) <= mc_fix_budget_bits_c
      report op & ": full-precision intermediate " & mc_fix_fmt_image(fmt) & " is "
             & integer'image(mc_fix_width(fmt)) & " bits, over the "
             & integer'image(mc_fix_budget_bits_c) & "-bit budget"
      severity failure;
  end procedure;

  -- Width of the signed value that carries any code of fmt: I + F + 1 (the
  -- code width when signed, one more when unsigned).
  function sgn_width(fmt : mc_fix_fmt_t) return natural is
  begin
    return fmt.i + fmt.f + 1;
  end function;

  -- The code a of a_fmt as a signed value of width sgn_width(a_fmt).
  function to_sgn(a : std_logic_vector; a_fmt : mc_fix_fmt_t) return signed is
    constant w_c  : natural := sgn_width(a_fmt);
    alias a_n     : std_logic_vector(a'length - 1 downto 0) is a;
    variable r_v  : signed(w_c - 1 downto 0);
  begin
    assert a'length = mc_fix_width(a_fmt)
      report "mc_fix: code of " & integer'image(a'length) & " bits for format "
             & mc_fix_fmt_image(a_fmt) & " of width " & integer'image(mc_fix_width(a_fmt))
      severity failure;
    if a_fmt.s = 1 then
      r_v := resize(signed(a_n), w_c);             -- same width: a copy
    else
      r_v := signed(resize(unsigned(a_n), w_c));   -- zero extension by one bit
    end if;
    return r_v;
  end function;

  -- Exact value of x (xf fractional bits) with f >= xf fractional bits, as a
  -- signed value of width w (w must hold it).
  function align(x : signed; xf, f : integer; w : natural) return signed is
    constant d_c : natural := f - xf;
    variable r_v : signed(w - 1 downto 0);
  begin
    r_v := (others => '0');
    r_v(w - 1 downto d_c) := resize(x, w - d_c);   -- sign extension, then << d
    return r_v;
  end function;

  function minimum_int(a, b : integer) return integer is
  begin
    if a < b then
      return a;
    end if;
    return b;
  end function;

  -- Width after rounding x (width xw) by she > 0 dropped bits (one carry bit
  -- of headroom), or after shifting it left by -sh >= 0 bits.
  function quot_width(xw : natural; sh, she : integer) return natural is
  begin
    if sh > 0 then
      return xw + 1 - she;
    end if;
    return xw - sh;
  end function;

  -- The resize of mc_fix.py (_resize) on a value x of x_fmt carried as a
  -- signed of width sgn_width(x_fmt): round the dropped fraction bits, then
  -- saturate or wrap to r_fmt.
  function resize_sgn(x : signed; x_fmt, r_fmt : mc_fix_fmt_t; rnd : mc_fix_rnd_t;
                      ovf : mc_fix_ovf_t; op : string) return std_logic_vector is
    constant xw_c  : natural := x'length;
    constant rw_c  : natural := mc_fix_width(r_fmt);
    constant sh_c  : integer := x_fmt.f - r_fmt.f;   -- dropped fraction bits (< 0: added)
    -- Dropping sh >= xw bits leaves x * 2**-sh in [-1/2, 1/2): every mode then
    -- gives the same code as dropping exactly xw bits (0, or -1 for FLOOR of a
    -- negative x), so the rounding works on at most xw bits.
    constant she_c : integer := minimum_int(sh_c, xw_c);
    constant yw_c  : natural := xw_c + 1;                    -- one carry bit of headroom
    constant qw_c  : natural := quot_width(xw_c, sh_c, she_c);
    -- value bits of r_fmt: a value fits iff all bits of q from t_c up are equal
    -- (signed) or zero (unsigned)
    constant t_c   : natural := rw_c - r_fmt.s;
    alias x_n      : signed(xw_c - 1 downto 0) is x;
    variable y_v   : signed(yw_c - 1 downto 0);
    variable c_v   : signed(yw_c - 1 downto 0);
    variable q_v   : signed(qw_c - 1 downto 0);
    variable r_v   : std_logic_vector(rw_c - 1 downto 0);
    variable fits_v : boolean;
  begin
    check_budget(x_fmt, op);
    check_budget(r_fmt, op);
    assert xw_c = sgn_width(x_fmt) report op & ": internal width mismatch" severity failure;

    -- 1. rounding of the dropped fractional bits (or exact left shift)
    if sh_c > 0 then
      -- q = floor((x + c) / 2**she) with the rounding constant c:
      --   FLOOR 0; ZERO 2**she - 1 when x < 0; HALF_UP 2**(she-1);
      --   HALF_EVEN 2**(she-1) - 1 + (bit she of x, the lsb of floor(x / 2**she)).
      y_v := resize(x_n, yw_c);
      c_v := (others => '0');
      case rnd is
        when mc_fix_rnd_floor =>
          null;
        when mc_fix_rnd_zero =>
          if x_n(xw_c - 1) = '1' then
            c_v(she_c - 1 downto 0) := (others => '1');
          end if;
        when mc_fix_rnd_half_up =>
          c_v(she_c - 1) := '1';
        when mc_fix_rnd_half_even =>
          if y_v(she_c) = '1' then
            c_v(she_c - 1) := '1';
          elsif she_c >= 2 then
            c_v(she_c - 2 downto 0) := (others => '1');
          end if;
      end case;
      if rnd /= mc_fix_rnd_floor then
        y_v := mc_fix_sadd(y_v, c_v);   -- cannot overflow: one bit of headroom
      end if;
      q_v := y_v(yw_c - 1 downto she_c);   -- floor division by 2**she
    elsif sh_c < 0 then
      check_budget((s => x_fmt.s, i => x_fmt.i, f => r_fmt.f), op);
      q_v := (others => '0');
      q_v(qw_c - 1 downto -sh_c) := x_n;   -- exact: x * 2**-sh
    else
      q_v := x_n;
    end if;

    -- 2. overflow
    fits_v := true;
    for k in qw_c - 1 downto t_c loop   -- null range when q is narrow enough
      if q_v(k) /= q_v(qw_c - 1) then
        fits_v := false;
      end if;
    end loop;
    if r_fmt.s = 0 and q_v(qw_c - 1) = '1' then
      fits_v := false;   -- negative value, unsigned result
    end if;

    if ovf = mc_fix_ovf_sat and not fits_v then
      if q_v(qw_c - 1) = '1' then   -- below the minimum
        r_v := (others => '0');
        if r_fmt.s = 1 then
          r_v(rw_c - 1) := '1';
        end if;
      else                         -- above the maximum
        r_v := (others => '1');
        if r_fmt.s = 1 then
          r_v(rw_c - 1) := '0';
        end if;
      end if;
    elsif qw_c >= rw_c then
      r_v := std_logic_vector(q_v(rw_c - 1 downto 0));   -- wrap: keep the low bits
    else
      r_v := std_logic_vector(resize(q_v, rw_c));        -- widen: sign extension
    end if;
    return r_v;
  end function;

  -- --- the primitives ----------------------------------------------------------

  function mc_fix_resize(a : std_logic_vector; a_fmt, r_fmt : mc_fix_fmt_t;
                         rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector is
  begin
    return resize_sgn(to_sgn(a, a_fmt), a_fmt, r_fmt, rnd, ovf, "mc_fix_resize");
  end function;

  function mc_fix_round(a : std_logic_vector; a_fmt, r_fmt : mc_fix_fmt_t;
                        rnd : mc_fix_rnd_t) return std_logic_vector is
  begin
    return resize_sgn(to_sgn(a, a_fmt), a_fmt, r_fmt, rnd, mc_fix_ovf_wrap, "mc_fix_round");
  end function;

  function mc_fix_saturate(a : std_logic_vector; a_fmt, r_fmt : mc_fix_fmt_t;
                           ovf : mc_fix_ovf_t) return std_logic_vector is
  begin
    return resize_sgn(to_sgn(a, a_fmt), a_fmt, r_fmt, mc_fix_rnd_floor, ovf, "mc_fix_saturate");
  end function;

  function mc_fix_add(a : std_logic_vector; a_fmt : mc_fix_fmt_t;
                      b : std_logic_vector; b_fmt : mc_fix_fmt_t;
                      r_fmt : mc_fix_fmt_t; rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector is
    constant full_c : mc_fix_fmt_t := mc_fix_add_fmt(a_fmt, b_fmt);
    constant fw_c   : natural := sgn_width(full_c);
    variable x_v    : signed(fw_c - 1 downto 0);
  begin
    check_budget(full_c, "mc_fix_add");
    x_v := mc_fix_sadd(align(to_sgn(a, a_fmt), a_fmt.f, full_c.f, fw_c), align(to_sgn(b, b_fmt), b_fmt.f, full_c.f, fw_c));
    return resize_sgn(x_v, full_c, r_fmt, rnd, ovf, "mc_fix_add");
  end function;

  function mc_fix_sub(a : std_logic_vector; a_fmt : mc_fix_fmt_t;
                      b : std_logic_vector; b_fmt : mc_fix_fmt_t;
                      r_fmt : mc_fix_fmt_t; rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector is
    constant full_c : mc_fix_fmt_t := mc_fix_sub_fmt(a_fmt, b_fmt);
    constant fw_c   : natural := sgn_width(full_c);
    variable x_v    : signed(fw_c - 1 downto 0);
  begin
    check_budget(full_c, "mc_fix_sub");
    x_v := mc_fix_ssub(align(to_sgn(a, a_fmt), a_fmt.f, full_c.f, fw_c), align(to_sgn(b, b_fmt), b_fmt.f, full_c.f, fw_c));
    return resize_sgn(x_v, full_c, r_fmt, rnd, ovf, "mc_fix_sub");
  end function;

  function mc_fix_smul(a, b : signed) return signed is
    -- pragma translate_off
    constant n_c  : natural := a'length + b'length;
    -- limbs of 14 bits: a limb product is < 2**28, so a column of up to 7 of
    -- them and its carry stays within a 32-bit integer (n_c <= 98)
    constant lb_c : natural := 14;
    constant nl_c : natural := (n_c + lb_c - 1) / lb_c;
    type limbs_t is array (0 to nl_c) of natural;
    alias a_n     : signed(a'length - 1 downto 0) is a;
    alias b_n     : signed(b'length - 1 downto 0) is b;
    variable la, lb, lp : limbs_t;
    variable r    : signed(n_c - 1 downto 0);
    variable c, w : natural;
    variable xa, xb : std_logic;
    -- pragma translate_on
  begin
    -- pragma translate_off
    if a'length > 0 and b'length > 0 and nl_c <= 7 then
      -- a and b sign-extended to n_c bits, as limbs: the low n_c bits of their
      -- product are a b (it fits n_c bits signed)
      la := (others => 0);
      lb := (others => 0);
      w  := 1;
      for k in 0 to n_c - 1 loop
        if k mod lb_c = 0 then
          w := 1;
        end if;
        xa := a_n(minimum(k, a'length - 1));
        xb := b_n(minimum(k, b'length - 1));
        case xa is   -- numeric_std's TO_01: 'H' is '1', 'L' is '0'
          when '1' | 'H' => la(k / lb_c) := la(k / lb_c) + w;
          when '0' | 'L' => null;
          when others    => return (n_c - 1 downto 0 => 'X');
        end case;
        case xb is
          when '1' | 'H' => lb(k / lb_c) := lb(k / lb_c) + w;
          when '0' | 'L' => null;
          when others    => return (n_c - 1 downto 0 => 'X');
        end case;
        w := 2 * w;
      end loop;
      -- the low nl_c limbs of the product, column by column with the carry
      c := 0;
      for k in 0 to nl_c - 1 loop
        for i in 0 to k loop
          c := c + la(i) * lb(k - i);
        end loop;
        lp(k) := c mod 2**lb_c;
        c     := c / 2**lb_c;
      end loop;
      for k in 0 to n_c - 1 loop
        if lp(k / lb_c) mod 2 = 1 then
          r(k) := '1';
        else
          r(k) := '0';
        end if;
        lp(k / lb_c) := lp(k / lb_c) / 2;
      end loop;
      return r;
    end if;
    -- pragma translate_on
    return a * b;
  end function;

  -- pragma translate_off
  -- a + b (sub: a - b = a + not b + 1) of numeric_std in a simulator: one pass
  -- over the bits with an integer carry; 'X' for any metavalue
  function add_sim(a, b : signed; sub : boolean) return signed is
    constant n_c : natural := maximum(a'length, b'length);
    alias a_n    : signed(a'length - 1 downto 0) is a;
    alias b_n    : signed(b'length - 1 downto 0) is b;
    variable r   : signed(n_c - 1 downto 0);
    variable c   : natural := 0;
    variable xb  : std_logic;
  begin
    if sub then
      c := 1;
    end if;
    for k in 0 to n_c - 1 loop
      xb := b_n(minimum(k, b'length - 1));
      if sub then
        xb := not xb;
      end if;
      case a_n(minimum(k, a'length - 1)) is
        when '1' | 'H' => c := c + 1;
        when '0' | 'L' => null;
        when others    => return (n_c - 1 downto 0 => 'X');
      end case;
      case xb is
        when '1' | 'H' => c := c + 1;
        when '0' | 'L' => null;
        when others    => return (n_c - 1 downto 0 => 'X');
      end case;
      if c mod 2 = 1 then
        r(k) := '1';
      else
        r(k) := '0';
      end if;
      c := c / 2;
    end loop;
    return r;
  end function;
  -- pragma translate_on

  function mc_fix_sadd(a, b : signed) return signed is
  begin
    -- pragma translate_off
    if a'length > 0 and b'length > 0 then
      return add_sim(a, b, false);
    end if;
    -- pragma translate_on
    return a + b;
  end function;

  function mc_fix_ssub(a, b : signed) return signed is
  begin
    -- pragma translate_off
    if a'length > 0 and b'length > 0 then
      return add_sim(a, b, true);
    end if;
    -- pragma translate_on
    return a - b;
  end function;

  function mc_fix_mult(a : std_logic_vector; a_fmt : mc_fix_fmt_t;
                       b : std_logic_vector; b_fmt : mc_fix_fmt_t;
                       r_fmt : mc_fix_fmt_t; rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector is
    constant full_c : mc_fix_fmt_t := mc_fix_mult_fmt(a_fmt, b_fmt);
    constant fw_c   : natural := sgn_width(full_c);
    -- product of the two carried values: fw_c or fw_c + 1 bits, value fits fw_c
    variable p_v    : signed(sgn_width(a_fmt) + sgn_width(b_fmt) - 1 downto 0);
  begin
    check_budget(full_c, "mc_fix_mult");
    p_v := mc_fix_smul(to_sgn(a, a_fmt), to_sgn(b, b_fmt));
    return resize_sgn(p_v(fw_c - 1 downto 0), full_c, r_fmt, rnd, ovf, "mc_fix_mult");
  end function;

  function mc_fix_neg(a : std_logic_vector; a_fmt, r_fmt : mc_fix_fmt_t;
                      rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector is
    constant full_c : mc_fix_fmt_t := mc_fix_neg_fmt(a_fmt);
    constant fw_c   : natural := sgn_width(full_c);
    variable x_v    : signed(fw_c - 1 downto 0);
  begin
    x_v := -resize(to_sgn(a, a_fmt), fw_c);
    return resize_sgn(x_v, full_c, r_fmt, rnd, ovf, "mc_fix_neg");
  end function;

  function mc_fix_abs(a : std_logic_vector; a_fmt, r_fmt : mc_fix_fmt_t;
                      rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector is
    constant full_c : mc_fix_fmt_t := mc_fix_abs_fmt(a_fmt);
    constant fw_c   : natural := sgn_width(full_c);
    variable x_v    : signed(fw_c - 1 downto 0);
  begin
    x_v := abs(resize(to_sgn(a, a_fmt), fw_c));
    return resize_sgn(x_v, full_c, r_fmt, rnd, ovf, "mc_fix_abs");
  end function;

  function mc_fix_shift(a : std_logic_vector; a_fmt : mc_fix_fmt_t; n : integer;
                        r_fmt : mc_fix_fmt_t; rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t) return std_logic_vector is
  begin
    -- the code is unchanged, only its meaning: a * 2**n in mc_fix_shift_fmt
    return resize_sgn(to_sgn(a, a_fmt), mc_fix_shift_fmt(a_fmt, n), r_fmt, rnd, ovf, "mc_fix_shift");
  end function;

end package body mc_fix_pkg;
