-- mc_current_pi: d and q current PI with the voltage-circle limit and
-- conditional-integration anti-windup (docs/algorithms.md, current loop).
--
-- Bit-true twin of firmware_model/fpga/mc_current_pi.py (class
-- mc_current_pi), which documents the arithmetic, the circle algorithm and
-- the error bounds; the benches prove the two equal
-- (cocotb_tests/test_mc_current_pi.py).  Per axis x in {d, q}:
--
--   e_x = i_x_ref - i_x;  p_x = cur_kp e_x;  inc_x = cur_ki_ts e_x     (exact)
--   t_x = p_x + s_x + inc_x                                             (exact)
--   over = |round(t)| > v_limit                                         (circle test)
--   s_x <= s_x if over and sgn(inc_x) = sgn(t_x), else s_x + inc_x      (SAT, never acts)
--   u_x = p_x + s_x;  v = u rounded to v_dq, or u scaled onto the circle if over
--
-- Circle test and limit on w = u (or t) rounded HALF_UP to mc_fmt_v_pi_sum_c
-- (F fractional bits), with a_x = |w_x|:
--   k = max(0, bitlen(max(a_d, a_q)) - (F+1));  b_x = a_x >> k
--   N = b_d**2 + b_q**2;  over = k > 0 or N > (v_limit 2**(F-F_vl))**2
--   r = isqrt(N - 1) + 1 (= ceil(sqrt(N)); restoring isqrt, 2 bits per clock)
--   v_x = sgn(w_x) floor(b_x v_limit 2**(F_out-F_vl) / r) (restoring division, 1 bit per clock)
--
-- Axes (generic axes_g): one integrator bank per axis, s_d_r / s_q_r flat
-- (axis a in bits (a+1)S-1 downto aS, for a VPI reader), the axis code
-- sampled with in_valid (an axis >= axes_g is ignored); with axes_g = 1 the
-- axis port may be left open.
--
-- Scaling and overflow: every product and sum before w is exact; w's SAT
-- and the integrator's SAT never act for the spec's formats (the model
-- checks the first from the formats; the second is proved in its docstring
-- and tested).
--
-- Timing (the contract of firmware_model/fpga/_block.py): a fixed schedule
-- of latency_c clocks per step (a token tok_r shifted from the input cycle), with
-- one pipelined multiplier for all its products (operand registers, then
-- mc_mult's three stages: a product issued in clock c is read in clock
-- c + 4).  Every adder, compare and shift has a clock of its own, so each
-- stage closes at 100 MHz with margin (hilkit fpga timing):
--   0-3    the errors; the products kp e_d, kp e_q, ki e_d, ki e_q issued
--   4-11   p, p + s, t = p + s + inc, w = round(t), |w|; beside them both
--          candidates of the integrator update (s kept: u = p + s; s
--          integrated: u = p + SAT(s + inc)), each rounded, and its |w|
--   11-17  normalise (k, then b = |w| >> k), b_d**2, b_q**2, the circle
--          test of t (b_q**2 > vl2 - b_d**2: one compare)
--   18     the update: the candidate the test chose (integrator, w, u
--          rounded to v_dq, |w|)
--   19-27  normalise, the squares, the dividends b scale, N - 1 and the
--          circle test of u
--   26..   isqrt of N - 1 (sqrt_iters_c clocks, two radicand bits each),
--          r = root + 1, the divisors r, 2r, 3r (2 clocks), radix-4
--          division (divr_iters_c clocks, two quotient bits each), output:
-- out_valid latency_c = 29 + sqrt_iters_c + divr_iters_c cycles after the
-- input (68 for the paper's spec), whatever the data.  II = latency_c:
-- in_valid is ignored while busy (once per PWM period is thousands of
-- clocks apart).  Outputs hold while out_valid = '0'.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;
use work.mc_axes_pkg.all;

entity mc_current_pi is
  generic (
    axes_g : positive := 1   -- axes sharing this instance: one integrator bank each
  );
  port (
    clk       : in  std_logic;
    rst       : in  std_logic;   -- synchronous, active high: integrators to zero
    in_valid  : in  std_logic;
    axis      : in  std_logic_vector(mc_axis_width(axes_g) - 1 downto 0) := (others => '0');
    i_d_ref   : in  std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    i_q_ref   : in  std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    i_d       : in  std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    i_q       : in  std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    out_valid : out std_logic;
    v_d       : out std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0);
    v_q       : out std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0)
  );
end entity mc_current_pi;

architecture rtl of mc_current_pi is
  constant i_fmt_c   : mc_fix_fmt_t := mc_fmt_i_dq_c;
  constant e_fmt_c   : mc_fix_fmt_t := mc_fmt_i_err_c;
  constant s_fmt_c   : mc_fix_fmt_t := mc_fmt_v_pi_int_c;
  constant w_fmt_c   : mc_fix_fmt_t := mc_fmt_v_pi_sum_c;
  constant v_fmt_c   : mc_fix_fmt_t := mc_fmt_v_dq_c;
  constant kp_fmt_c  : mc_fix_fmt_t := mc_cur_kp_fmt_c;
  constant ki_fmt_c  : mc_fix_fmt_t := mc_cur_ki_ts_fmt_c;
  constant vl_fmt_c  : mc_fix_fmt_t := mc_v_limit_fmt_c;
  constant p_fmt_c   : mc_fix_fmt_t := mc_fix_mult_fmt(kp_fmt_c, e_fmt_c);
  constant inc_fmt_c : mc_fix_fmt_t := mc_fix_mult_fmt(ki_fmt_c, e_fmt_c);
  constant ps_fmt_c  : mc_fix_fmt_t := mc_fix_add_fmt(p_fmt_c, s_fmt_c);
  constant t_fmt_c   : mc_fix_fmt_t := mc_fix_add_fmt(ps_fmt_c, inc_fmt_c);

  constant ww_c          : natural := mc_fix_width(w_fmt_c);
  constant b_bits_c      : natural := w_fmt_c.f + 1;              -- b_x < 2**(F+1)
  constant n_bits_c      : natural := 2 * b_bits_c + 1;           -- N < 2**(2F+3)
  constant sqrt_iters_c  : natural := (n_bits_c + 1) / 2;
  constant r_bits_c      : natural := sqrt_iters_c + 1;           -- r <= 2**sqrt_iters
  constant q_shift_c     : natural := v_fmt_c.f - vl_fmt_c.f;
  constant div_iters_c   : natural := mc_fix_width(vl_fmt_c) + q_shift_c;  -- quotient bits
  constant d_bits_c      : natural := b_bits_c + div_iters_c;     -- dividend b * scale
  constant divr_iters_c  : natural := (div_iters_c + 1) / 2;           -- radix-4 digits of the quotient
  constant c_sq_c        : natural := 26;                              -- first isqrt clock
  constant c_r_c         : natural := c_sq_c + sqrt_iters_c;           -- r = root + 1
  constant c_dv_c        : natural := c_r_c + 2;                       -- first division clock
  constant c_out_c       : natural := c_dv_c + divr_iters_c;           -- the output clock
  constant latency_c     : natural := c_out_c + 1;
  constant sw_c          : natural := mc_fix_width(s_fmt_c);
  -- the one multiplier: signed operands wide enough for every product it forms
  constant ma_bits_c     : natural := maximum(maximum(mc_fix_width(kp_fmt_c) + 1 - kp_fmt_c.s,
                                                    mc_fix_width(ki_fmt_c) + 1 - ki_fmt_c.s), b_bits_c + 1);
  constant mb_bits_c     : natural := maximum(maximum(mc_fix_width(e_fmt_c) + 1 - e_fmt_c.s, b_bits_c + 1),
                                            div_iters_c + 1);

  subtype e_word_t   is std_logic_vector(mc_fix_width(e_fmt_c) - 1 downto 0);
  subtype p_word_t   is std_logic_vector(mc_fix_width(p_fmt_c) - 1 downto 0);
  subtype inc_word_t is std_logic_vector(mc_fix_width(inc_fmt_c) - 1 downto 0);
  subtype s_word_t   is std_logic_vector(mc_fix_width(s_fmt_c) - 1 downto 0);
  subtype ps_word_t  is std_logic_vector(mc_fix_width(ps_fmt_c) - 1 downto 0);
  subtype t_word_t   is std_logic_vector(mc_fix_width(t_fmt_c) - 1 downto 0);
  subtype w_word_t   is std_logic_vector(ww_c - 1 downto 0);
  subtype v_word_t   is std_logic_vector(mc_fix_width(v_fmt_c) - 1 downto 0);

  -- (v_limit 2**(F - F_vl))**2, the squared radius in N's units
  function vl2 return unsigned is
    constant vl_c : unsigned(b_bits_c - 1 downto 0) :=
      shift_left(resize(unsigned(mc_v_limit_c), b_bits_c), w_fmt_c.f - vl_fmt_c.f);
  begin
    return resize(vl_c * vl_c, n_bits_c);
  end function;
  constant vl2_c   : unsigned(n_bits_c - 1 downto 0) := vl2;
  -- v_limit 2**(F_out - F_vl): the numerator scale of the division
  constant scale_c : unsigned(div_iters_c - 1 downto 0) :=
    shift_left(resize(unsigned(mc_v_limit_c), div_iters_c), q_shift_c);

  function sgn(x : std_logic_vector) return integer is
  begin
    if signed(x) > 0 then
      return 1;
    elsif signed(x) < 0 then
      return -1;
    end if;
    return 0;
  end function;

  -- integrator of axis a in a bank (constant slices: a mux)
  function bank(v : std_logic_vector; a : natural) return s_word_t is
    variable r : s_word_t := (others => '0');
  begin
    for j in 0 to axes_g - 1 loop
      if j = a then
        r := v((j + 1) * sw_c - 1 downto j * sw_c);
      end if;
    end loop;
    return r;
  end function;

  function mag(w : w_word_t) return unsigned is
    variable a_v : signed(ww_c downto 0);
  begin
    a_v := abs(resize(signed(w), ww_c + 1));
    return unsigned(a_v(ww_c - 1 downto 0));
  end function;

  constant rw_c  : natural := r_bits_c + 2;                  -- the remainder window: 4 rem + 3 < 4 r
  constant qw_c  : natural := 2 * divr_iters_c;              -- quotient bits (the top one 0)
  constant nw_c  : natural := n_bits_c + 2;                  -- signed circle-test words

  -- bitlen(m) - (F + 1), at least 0 (bitlen(max(a, b)) = bitlen(a or b))
  function norm_k(m : unsigned) return natural is
    variable k_v : natural range 0 to ww_c := 0;
  begin
    for j in ww_c - 1 downto b_bits_c loop
      if m(j) = '1' then
        k_v := j + 1 - b_bits_c;
        exit;
      end if;
    end loop;
    return k_v;
  end function;

  signal busy_r             : std_logic := '0';
  -- the schedule: tok_r(c) = '1' in clock c of a step (a token shifted along), the
  -- isqrt and the division clocks as flags (registered enables, nothing decoded)
  signal tok_r              : std_logic_vector(1 to latency_c - 1) := (others => '0');
  signal sq_run_r, dv_run_r : std_logic := '0';
  signal e_d_r, e_q_r       : e_word_t;
  signal ax_r               : natural range 0 to axes_g - 1 := 0;  -- the axis of the step
  signal s_d_r, s_q_r       : std_logic_vector(axes_g * sw_c - 1 downto 0) := (others => '0');  -- banks
  signal sd_r, sq_r         : s_word_t;                             -- the axis' integrators
  signal p_d_r, p_q_r       : p_word_t;
  signal inc_d_r, inc_q_r   : inc_word_t;
  signal ps_d_r, ps_q_r     : ps_word_t;                            -- p + s: u when s is kept
  signal ss_d_r, ss_q_r     : s_word_t;                             -- SAT(s + inc): s integrated
  signal ui_d_r, ui_q_r     : ps_word_t;                            -- u when s is integrated
  signal t_d_r, t_q_r       : t_word_t;
  signal isg_d_r, isg_q_r   : integer range -1 to 1 := 0;           -- sgn(inc)
  signal tsg_d_r, tsg_q_r   : integer range -1 to 1 := 0;           -- sgn(t)
  signal w_d_r, w_q_r       : w_word_t;                             -- round(t), then round(u)
  signal wk_d_r, wk_q_r     : w_word_t;                             -- round(u), s kept
  signal wi_d_r, wi_q_r     : w_word_t;                             -- round(u), s integrated
  signal vk_d_r, vk_q_r     : v_word_t;
  signal vi_d_r, vi_q_r     : v_word_t;
  signal vu_d_r, vu_q_r     : v_word_t;                             -- u rounded (unlimited output)
  signal a_d_r, a_q_r       : unsigned(ww_c - 1 downto 0);          -- |w|
  signal ak_d_r, ak_q_r     : unsigned(ww_c - 1 downto 0);
  signal ai_d_r, ai_q_r     : unsigned(ww_c - 1 downto 0);
  signal k_r                : natural range 0 to ww_c := 0;
  signal b_d_r, b_q_r       : unsigned(b_bits_c - 1 downto 0);
  signal big_r, over_r      : std_logic := '0';
  signal m_r, nm1_r         : signed(nw_c - 1 downto 0);            -- vl2 - b_d**2, b_d**2 - 1
  signal zd_r, nz_r         : std_logic := '0';                     -- b_d**2 = 0; N /= 0
  signal x_r                : unsigned(2 * sqrt_iters_c - 1 downto 0);   -- radicand, shifted left
  signal rem_r, root_r      : unsigned(r_bits_c + 1 downto 0);
  signal rd_d_r, rd_q_r     : unsigned(d_bits_c - 1 downto 0);      -- division remainders
  signal r_r                : unsigned(r_bits_c - 1 downto 0);
  signal r1_r, r2_r, r3_r   : unsigned(rw_c - 1 downto 0);         -- r, 2r, 3r
  signal rm_d_r, rm_q_r     : unsigned(rw_c - 1 downto 0);         -- partial remainders (< r)
  signal q_d_r, q_q_r       : unsigned(2 * divr_iters_c - 1 downto 0);
  signal ma_r               : signed(ma_bits_c - 1 downto 0) := (others => '0');
  signal mb_r               : signed(mb_bits_c - 1 downto 0) := (others => '0');
  signal mp                 : signed(ma_bits_c + mb_bits_c - 1 downto 0);
  signal iss_r              : std_logic := '0';                     -- ma_r, mb_r: a product issued
  signal vd_r, vq_r         : v_word_t := (others => '0');
  signal valid_r            : std_logic := '0';

  -- a code as a signed multiplier operand of n bits (unsigned codes zero-extended)
  function op(x : std_logic_vector; fmt : mc_fix_fmt_t; n : natural) return signed is
  begin
    if fmt.s = 1 then
      return resize(signed(x), n);
    end if;
    return signed(resize(unsigned(x), n));
  end function;

  -- one radix-4 digit of a restoring long division: the window rem 4 + the next two
  -- dividend bits, less the largest m r (m in 0..3) it holds; the dividend shifted on
  procedure div4(signal rm : inout unsigned; signal rd : inout unsigned; signal q : inout unsigned;
                 r1, r2, r3 : unsigned) is
    variable x_v, t1_v, t2_v, t3_v : signed(rw_c downto 0);
  begin
    x_v  := signed('0' & rm(rw_c - 3 downto 0) & rd(qw_c - 1 downto qw_c - 2));
    t1_v := mc_fix_ssub(x_v, signed('0' & r1));
    t2_v := mc_fix_ssub(x_v, signed('0' & r2));
    t3_v := mc_fix_ssub(x_v, signed('0' & r3));
    rd   <= shift_left(rd, 2);
    if t3_v >= 0 then
      rm <= unsigned(t3_v(rw_c - 1 downto 0));
      q  <= shift_left(q, 2) or to_unsigned(3, q'length);
    elsif t2_v >= 0 then
      rm <= unsigned(t2_v(rw_c - 1 downto 0));
      q  <= shift_left(q, 2) or to_unsigned(2, q'length);
    elsif t1_v >= 0 then
      rm <= unsigned(t1_v(rw_c - 1 downto 0));
      q  <= shift_left(q, 2) or to_unsigned(1, q'length);
    else
      rm <= unsigned(x_v(rw_c - 1 downto 0));
      q  <= shift_left(q, 2);
    end if;
  end procedure;

begin

  -- The one multiplier of the block, time-shared by every product of a step
  -- (kp e_d, kp e_q, ki e_d, ki e_q; b_d**2, b_q**2 in both passes; the
  -- dividends b_d scale, b_q scale): operands into ma_r / mb_r by the
  -- schedule, the exact product mc_mult's three stages later.  Nothing
  -- else in this entity multiplies.
  u_mult : entity work.mc_mult
    generic map (a_w => ma_bits_c, b_w => mb_bits_c, in_reg_g => false)   -- ma_r, mb_r are its operand registers
    port map (clk => clk, en => iss_r, a => ma_r, b => mb_r, p => mp);

  assert s_fmt_c.f = inc_fmt_c.f and s_fmt_c.s = 1 and w_fmt_c.f <= t_fmt_c.f
         and vl_fmt_c.s = 0 and vl_fmt_c.i <= 1 and vl_fmt_c.f <= w_fmt_c.f and q_shift_c >= 0
         and n_bits_c <= 62 and d_bits_c <= 62 and sqrt_iters_c >= 2 and d_bits_c > qw_c
    report "mc_current_pi: formats outside what the model accepts (see mc_current_pi.py)" severity failure;

  p_reg : process (clk)
    variable e_v              : e_word_t;
    variable s_v              : s_word_t;
    variable b_v              : unsigned(b_bits_c - 1 downto 0);
    variable n_v              : signed(nw_c - 1 downto 0);
    variable keep_v           : boolean;
    variable rem_v, trial_v   : unsigned(r_bits_c + 1 downto 0);
  begin
    if rising_edge(clk) then
      valid_r <= '0';
      iss_r   <= '0';
      if busy_r = '0' then
        -- the input cycle (0): the errors, the first product issued (loaded with in_valid
        -- only: idle, nothing here is re-evaluated every clock)
        if in_valid = '1' then
          e_v  := mc_fix_sub(i_d_ref, i_fmt_c, i_d, i_fmt_c, e_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          ma_r <= op(mc_cur_kp_c, kp_fmt_c, ma_bits_c);
          iss_r <= '1';
          mb_r <= op(e_v, e_fmt_c, mb_bits_c);
        end if;
        if in_valid = '1' and unsigned(axis) < axes_g then
          ax_r   <= to_integer(unsigned(axis));
          e_d_r  <= e_v;
          e_q_r  <= mc_fix_sub(i_q_ref, i_fmt_c, i_q, i_fmt_c, e_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          busy_r <= '1';
          tok_r  <= (1 => '1', others => '0');
        end if;
      else
        -- (a simulator assigns only the bits that change -- the token's two -- where
        -- hardware shifts them all: the same values, 2 transactions a clock, not 67)
        if mc_fix_sim_c then
          for c in latency_c - 1 downto 2 loop
            if tok_r(c) /= tok_r(c - 1) then
              tok_r(c) <= tok_r(c - 1);
            end if;
          end loop;
          if tok_r(1) /= '0' then
            tok_r(1) <= '0';
          end if;
        else
          tok_r <= '0' & tok_r(1 to latency_c - 2);
        end if;
        -- the multiplier's operands (each product read 4 clocks after its issue)
        if tok_r(1) = '1' then
          ma_r <= op(mc_cur_kp_c, kp_fmt_c, ma_bits_c);
          iss_r <= '1';
          mb_r <= op(e_q_r, e_fmt_c, mb_bits_c);
        end if;
        if tok_r(2) = '1' then
          ma_r <= op(mc_cur_ki_ts_c, ki_fmt_c, ma_bits_c);
          iss_r <= '1';
          mb_r <= op(e_d_r, e_fmt_c, mb_bits_c);
        end if;
        if tok_r(3) = '1' then
          ma_r <= op(mc_cur_ki_ts_c, ki_fmt_c, ma_bits_c);
          iss_r <= '1';
          mb_r <= op(e_q_r, e_fmt_c, mb_bits_c);
        end if;
        if tok_r(13) = '1' or tok_r(21) = '1' then
          ma_r <= signed(resize(b_q_r, ma_bits_c));
          iss_r <= '1';
          mb_r <= signed(resize(b_q_r, mb_bits_c));
        end if;
        if tok_r(22) = '1' then
          ma_r <= signed(resize(b_d_r, ma_bits_c));
          iss_r <= '1';
          mb_r <= signed(resize(scale_c, mb_bits_c));
        end if;
        if tok_r(23) = '1' then
          ma_r <= signed(resize(b_q_r, ma_bits_c));
          iss_r <= '1';
          mb_r <= signed(resize(scale_c, mb_bits_c));
        end if;

        -- the products kp e, ki e
        if tok_r(1) = '1' then
          sd_r <= bank(s_d_r, ax_r);
          sq_r <= bank(s_q_r, ax_r);
        end if;
        if tok_r(4) = '1' then
          p_d_r <= std_logic_vector(resize(mp, p_word_t'length));
        end if;
        if tok_r(5) = '1' then
          p_q_r  <= std_logic_vector(resize(mp, p_word_t'length));
          ps_d_r <= mc_fix_add(p_d_r, p_fmt_c, sd_r, s_fmt_c, ps_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        end if;
        if tok_r(6) = '1' then
          inc_d_r <= std_logic_vector(resize(mp, inc_word_t'length));
          ps_q_r  <= mc_fix_add(p_q_r, p_fmt_c, sq_r, s_fmt_c, ps_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          wk_d_r  <= mc_fix_resize(ps_d_r, ps_fmt_c, w_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          vk_d_r  <= mc_fix_resize(ps_d_r, ps_fmt_c, v_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
        end if;
        -- the trial sums t = p + s + inc and both candidates of the update
        if tok_r(7) = '1' then
          inc_q_r <= std_logic_vector(resize(mp, inc_word_t'length));
          t_d_r   <= mc_fix_add(ps_d_r, ps_fmt_c, inc_d_r, inc_fmt_c, t_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          ss_d_r  <= mc_fix_add(sd_r, s_fmt_c, inc_d_r, inc_fmt_c, s_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_sat);
          isg_d_r <= sgn(inc_d_r);
          wk_q_r  <= mc_fix_resize(ps_q_r, ps_fmt_c, w_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          vk_q_r  <= mc_fix_resize(ps_q_r, ps_fmt_c, v_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          ak_d_r  <= mag(wk_d_r);
        end if;
        if tok_r(8) = '1' then
          t_q_r   <= mc_fix_add(ps_q_r, ps_fmt_c, inc_q_r, inc_fmt_c, t_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          ss_q_r  <= mc_fix_add(sq_r, s_fmt_c, inc_q_r, inc_fmt_c, s_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_sat);
          isg_q_r <= sgn(inc_q_r);
          w_d_r   <= mc_fix_resize(t_d_r, t_fmt_c, w_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          tsg_d_r <= sgn(t_d_r);
          ui_d_r  <= mc_fix_add(p_d_r, p_fmt_c, ss_d_r, s_fmt_c, ps_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          ak_q_r  <= mag(wk_q_r);
        end if;
        if tok_r(9) = '1' then
          w_q_r   <= mc_fix_resize(t_q_r, t_fmt_c, w_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          tsg_q_r <= sgn(t_q_r);
          a_d_r   <= mag(w_d_r);
          ui_q_r  <= mc_fix_add(p_q_r, p_fmt_c, ss_q_r, s_fmt_c, ps_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          wi_d_r  <= mc_fix_resize(ui_d_r, ps_fmt_c, w_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          vi_d_r  <= mc_fix_resize(ui_d_r, ps_fmt_c, v_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
        end if;
        if tok_r(10) = '1' then
          a_q_r  <= mag(w_q_r);
          wi_q_r <= mc_fix_resize(ui_q_r, ps_fmt_c, w_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          vi_q_r <= mc_fix_resize(ui_q_r, ps_fmt_c, v_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          ai_d_r <= mag(wi_d_r);
        end if;
        if tok_r(11) = '1' then
          ai_q_r <= mag(wi_q_r);
        end if;
        -- normalisation (both passes): k, then b = |w| >> k, b_d**2 issued
        if tok_r(11) = '1' or tok_r(19) = '1' then
          k_r <= norm_k(a_d_r or a_q_r);
        end if;
        if tok_r(12) = '1' or tok_r(20) = '1' then
          b_v   := resize(shift_right(a_d_r, k_r), b_bits_c);
          b_d_r <= b_v;
          b_q_r <= resize(shift_right(a_q_r, k_r), b_bits_c);
          big_r <= '1' when k_r > 0 else '0';
          ma_r  <= signed(resize(b_v, ma_bits_c));
          iss_r <= '1';
          mb_r  <= signed(resize(b_v, mb_bits_c));
        end if;
        -- the circle test: over = k > 0 or b_d**2 + b_q**2 > vl2, as b_q**2 > vl2 - b_d**2
        if tok_r(16) = '1' or tok_r(24) = '1' then
          m_r   <= signed(resize(vl2_c, nw_c)) - resize(mp, nw_c);
          nm1_r <= resize(mp, nw_c) - 1;
          zd_r  <= '1' when mp = 0 else '0';
        end if;
        if tok_r(17) = '1' or tok_r(25) = '1' then
          over_r <= '1' when big_r = '1' or resize(mp, nw_c) > m_r else '0';
        end if;
        -- the update, on the trial test: the integrator kept or integrated, and its u
        if tok_r(18) = '1' then
          keep_v := over_r = '1' and isg_d_r = tsg_d_r;
          s_v    := sd_r when keep_v else ss_d_r;
          for j in 0 to axes_g - 1 loop
            if j = ax_r then
              s_d_r((j + 1) * sw_c - 1 downto j * sw_c) <= s_v;
            end if;
          end loop;
          a_d_r  <= ak_d_r when keep_v else ai_d_r;
          w_d_r  <= wk_d_r when keep_v else wi_d_r;
          vu_d_r <= vk_d_r when keep_v else vi_d_r;
          keep_v := over_r = '1' and isg_q_r = tsg_q_r;
          s_v    := sq_r when keep_v else ss_q_r;
          for j in 0 to axes_g - 1 loop
            if j = ax_r then
              s_q_r((j + 1) * sw_c - 1 downto j * sw_c) <= s_v;
            end if;
          end loop;
          a_q_r  <= ak_q_r when keep_v else ai_q_r;
          w_q_r  <= wk_q_r when keep_v else wi_q_r;
          vu_q_r <= vk_q_r when keep_v else vi_q_r;
        end if;
        -- N - 1, the radicand of the isqrt (0 for N = 0)
        if tok_r(25) = '1' then
          n_v := nm1_r + resize(mp, nw_c);
          if zd_r = '1' and mp = 0 then
            x_r  <= (others => '0');
            nz_r <= '0';
          else
            x_r  <= resize(unsigned(n_v), x_r'length);
            nz_r <= '1';
          end if;
          rem_r  <= (others => '0');
          root_r <= (others => '0');
        end if;
        -- the dividends b scale
        if tok_r(26) = '1' then
          rd_d_r <= resize(unsigned(mp), d_bits_c);
        end if;
        if tok_r(27) = '1' then
          rd_q_r <= resize(unsigned(mp), d_bits_c);
        end if;
        -- (the root and the quotients are used only when the output is limited: their
        -- datapath is enabled by over_r, the schedule is not -- the same outputs and
        -- latency, and half the simulated work)
        -- restoring isqrt of N - 1, two radicand bits per clock
        if tok_r(c_sq_c - 1) = '1' then
          sq_run_r <= '1';
        elsif tok_r(c_r_c - 1) = '1' then
          sq_run_r <= '0';
        end if;
        if tok_r(c_dv_c - 1) = '1' then
          dv_run_r <= '1';
        elsif tok_r(c_out_c - 1) = '1' then
          dv_run_r <= '0';
        end if;
        if sq_run_r = '1' and over_r = '1' then
          rem_v   := shift_left(rem_r, 2) or resize(x_r(x_r'high downto x_r'high - 1), rem_v'length);
          trial_v := shift_left(root_r, 2) or to_unsigned(1, trial_v'length);
          x_r     <= shift_left(x_r, 2);
          if rem_v >= trial_v then
            rem_r  <= unsigned(mc_fix_ssub(signed(rem_v), signed(trial_v)));
            root_r <= shift_left(root_r, 1) or to_unsigned(1, root_r'length);
          else
            rem_r  <= rem_v;
            root_r <= shift_left(root_r, 1);
          end if;
        end if;
        -- r = ceil(sqrt(N)) = isqrt(N - 1) + 1 (1 for N = 0, where b = 0); r, 2r, 3r times 4**(J-1)
        if tok_r(c_r_c) = '1' then
          if nz_r = '0' then
            r_r <= to_unsigned(1, r_bits_c);
          else
            r_r <= resize(root_r, r_bits_c) + 1;
          end if;
        end if;
        if tok_r(c_r_c + 1) = '1' then
          r1_r   <= resize(r_r, rw_c);
          r2_r   <= shift_left(resize(r_r, rw_c), 1);
          r3_r   <= resize(r_r, rw_c) + shift_left(resize(r_r, rw_c), 1);
          -- the dividend's bits above the quotient's: below r, as b scale / r < 2**div_iters
          rm_d_r <= resize(shift_right(rd_d_r, qw_c), rw_c);
          rm_q_r <= resize(shift_right(rd_q_r, qw_c), rw_c);
          q_d_r  <= (others => '0');
          q_q_r  <= (others => '0');
        end if;
        -- radix-4 restoring division b scale / r, two quotient bits per clock
        if dv_run_r = '1' and over_r = '1' then
          div4(rm_d_r, rd_d_r, q_d_r, r1_r, r2_r, r3_r);
          div4(rm_q_r, rd_q_r, q_q_r, r1_r, r2_r, r3_r);
        end if;
        -- the realised output
        if tok_r(c_out_c) = '1' then
          if over_r = '1' then
            if signed(w_d_r) < 0 then
              vd_r <= std_logic_vector(-resize(signed('0' & q_d_r(div_iters_c - 1 downto 0)), v_word_t'length));
            else
              vd_r <= std_logic_vector(resize(signed('0' & q_d_r(div_iters_c - 1 downto 0)), v_word_t'length));
            end if;
            if signed(w_q_r) < 0 then
              vq_r <= std_logic_vector(-resize(signed('0' & q_q_r(div_iters_c - 1 downto 0)), v_word_t'length));
            else
              vq_r <= std_logic_vector(resize(signed('0' & q_q_r(div_iters_c - 1 downto 0)), v_word_t'length));
            end if;
          else
            vd_r <= vu_d_r;
            vq_r <= vu_q_r;
          end if;
          valid_r <= '1';
          busy_r  <= '0';
        end if;
      end if;
      if rst = '1' then
        busy_r  <= '0';
        tok_r   <= (others => '0');
        sq_run_r <= '0';
        dv_run_r <= '0';
        s_d_r   <= (others => '0');
        s_q_r   <= (others => '0');
        valid_r <= '0';
      end if;
    end if;
  end process p_reg;

  out_valid <= valid_r;
  v_d       <= vd_r;
  v_q       <= vq_r;

end architecture rtl;
