-- mc_svpwm: stationary-frame voltage references to PWM compare values
-- (space-vector PWM by min-max zero-sequence injection).
--
-- Bit-true twin of firmware_model/fpga/mc_svpwm.py (class mc_svpwm), which
-- documents the per-unit scaling, the arithmetic and its error bound; the
-- benches prove the two equal (cocotb_tests/test_mc_svpwm.py).
--
-- Convention: centre-aligned up/down counter 0 .. P .. 0 (P = mc_pwm_period_c,
-- the half period); the high-side gate of phase x is on while
-- counter < cmp_x (mc_pwm: < counting up, <= counting down, so exactly
-- 2 cmp_x of the 2P clocks), so the duty is cmp_x / P and cmp_x = P/2 is
-- zero volts.
--
--   cmp_x = P/2 + g (v_x + o),  g = P/sqrt(3) = mc_svpwm_gain_c (generated)
--   v_a = v_alpha, v_b,c = -v_alpha/2 +- (sqrt(3)/2) v_beta, o = -(max + min)/2
--   (v in units of vdc/sqrt(3); g sqrt(3)/2 = P/2 makes the v_beta terms exact)
--
-- Scaling and overflow: X = G A, Y = P B 2**Fg exact; a = 2X, b = Y - X,
-- c = -X - Y (weight 2**-(s-1) counts, s = Fv + Fg + 2); each output
-- (2x - max - min + (P + 1) 2**(s-1)) >> s -- one rounding (HALF_UP) of the
-- exact value -- then clamped to [0, P].  All words w_c bits, wide enough
-- for any input code (no wrap anywhere).
--
-- Timing (the contract of firmware_model/fpga/_block.py): latency 4 cycles,
-- one vector per clock.  Cycle 1: the products X, Y; cycle 2: a, b, c;
-- cycle 3: max + min; cycle 4: rounding and clamping into the output
-- registers.  Outputs hold while out_valid = '0'.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;

entity mc_svpwm is
  port (
    clk       : in  std_logic;
    rst       : in  std_logic;   -- synchronous, active high
    in_valid  : in  std_logic;
    v_alpha   : in  std_logic_vector(mc_fix_width(mc_fmt_v_alpha_beta_c) - 1 downto 0);
    v_beta    : in  std_logic_vector(mc_fix_width(mc_fmt_v_alpha_beta_c) - 1 downto 0);
    out_valid : out std_logic;
    cmp_a     : out std_logic_vector(mc_fix_width(mc_fmt_pwm_compare_c) - 1 downto 0);
    cmp_b     : out std_logic_vector(mc_fix_width(mc_fmt_pwm_compare_c) - 1 downto 0);
    cmp_c     : out std_logic_vector(mc_fix_width(mc_fmt_pwm_compare_c) - 1 downto 0)
  );
end entity mc_svpwm;

architecture rtl of mc_svpwm is
  constant v_fmt_c : mc_fix_fmt_t := mc_fmt_v_alpha_beta_c;
  constant g_fmt_c : mc_fix_fmt_t := mc_svpwm_gain_fmt_c;
  constant wv_c    : natural := mc_fix_width(v_fmt_c);
  constant wg_c    : natural := mc_fix_width(g_fmt_c);
  constant wp_c    : natural := mc_fix_width(mc_pwm_period_fmt_c);
  constant wo_c    : natural := mc_fix_width(mc_fmt_pwm_compare_c);
  constant fg_c    : natural := g_fmt_c.f;
  constant s_c     : natural := v_fmt_c.f + g_fmt_c.f + 2;

  -- |X|, |Y| < 2**(wv + max(wg, wp + Fg) - 1); 2x - max - min + K is below 8 times that
  constant w_c : natural := wv_c + maximum(wg_c, wp_c + fg_c) + 5;
  subtype word_t is signed(w_c - 1 downto 0);

  constant g_c : word_t := signed(resize(unsigned(mc_svpwm_gain_c), w_c));
  constant p_c : word_t := signed(resize(unsigned(mc_pwm_period_c), w_c));
  -- P/2 plus the HALF_UP half, weight 2**-s: (P + 1) 2**(s-1)
  constant k_c : word_t := shift_left(p_c + 1, s_c - 1);

  function clamp_cmp(n : word_t) return std_logic_vector is
    variable q : word_t;
  begin
    q := shift_right(n, s_c);
    if q < 0 then
      q := (others => '0');
    elsif q > p_c then
      q := p_c;
    end if;
    return std_logic_vector(resize(unsigned(q), wo_c));
  end function;

  signal x_r, y_r             : word_t := (others => '0');
  signal a_r, b_r, c_r        : word_t := (others => '0');
  signal a3_r, b3_r, c3_r     : word_t := (others => '0');
  signal mm_r                 : word_t := (others => '0');
  signal v1_r, v2_r, v3_r     : std_logic := '0';
  signal v4_r                 : std_logic := '0';
  signal ca_r, cb_r, cc_r     : std_logic_vector(wo_c - 1 downto 0) := (others => '0');
begin

  p_reg : process (clk)
    variable mx, mn : word_t;
  begin
    if rising_edge(clk) then
      -- stage 1: exact products X = G A, Y = P B 2**Fg
      if in_valid = '1' then
        x_r <= resize(signed(v_alpha) * g_c(wg_c downto 0), w_c);
        y_r <= shift_left(resize(signed(v_beta) * p_c(wp_c downto 0), w_c), fg_c);
      end if;
      v1_r <= in_valid;
      -- stage 2: the phase values (a + b + c = 0)
      if v1_r = '1' then
        a_r <= shift_left(x_r, 1);
        b_r <= y_r - x_r;
        c_r <= -x_r - y_r;
      end if;
      v2_r <= v1_r;
      -- stage 3: max + min (the zero sequence, times -2)
      if v2_r = '1' then
        mx := a_r;
        mn := a_r;
        if b_r > mx then mx := b_r; end if;
        if c_r > mx then mx := c_r; end if;
        if b_r < mn then mn := b_r; end if;
        if c_r < mn then mn := c_r; end if;
        mm_r <= mx + mn;
        a3_r <= a_r;
        b3_r <= b_r;
        c3_r <= c_r;
      end if;
      v3_r <= v2_r;
      -- stage 4: one rounding, clamp to [0, P]
      if v3_r = '1' then
        ca_r <= clamp_cmp(shift_left(a3_r, 1) - mm_r + k_c);
        cb_r <= clamp_cmp(shift_left(b3_r, 1) - mm_r + k_c);
        cc_r <= clamp_cmp(shift_left(c3_r, 1) - mm_r + k_c);
      end if;
      v4_r <= v3_r;
      if rst = '1' then
        v1_r <= '0';
        v2_r <= '0';
        v3_r <= '0';
        v4_r <= '0';
      end if;
    end if;
  end process p_reg;

  out_valid <= v4_r;
  cmp_a     <= ca_r;
  cmp_b     <= cb_r;
  cmp_c     <= cc_r;

end architecture rtl;
