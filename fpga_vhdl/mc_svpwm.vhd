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
-- Timing (the contract of firmware_model/fpga/_block.py): latency 9 cycles,
-- one vector per clock.  Cycles 1-4: the products X, Y (mc_mult); cycle 5:
-- a, b, c; cycle 6: the pairwise compares (c > b is -X - Y > Y - X, i.e.
-- Y < 0: Y's sign, no compare -- its 51-bit compare was the critical path of
-- the block and of the three-axis top at grade 6, seeds 2 and 3); cycle 7: max + min
-- (selected by the compares) and 2x + K per phase; cycle 8: 2x + K - max -
-- min; cycle 9: rounding and clamping into the output registers.  Outputs
-- hold while out_valid = '0'.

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

  -- the products' operands (an unsigned code zero-extended) and results
  constant gop_c : signed(wg_c downto 0) := g_c(wg_c downto 0);
  constant pop_c : signed(wp_c downto 0) := p_c(wp_c downto 0);
  signal xp    : signed(wv_c + wg_c downto 0);   -- G A, 4 clocks after the input
  signal yp    : signed(wv_c + wp_c downto 0);   -- P B
  signal vp_r  : std_logic_vector(1 to 4) := (others => '0');

  signal a_r, b_r, c_r        : word_t := (others => '0');
  signal ab_r, ac_r, bc_r     : std_logic := '0';            -- b > a, c > a, c > b
  signal yn_r                 : std_logic := '0';            -- Y < 0 (c > b)
  signal a6_r, b6_r, c6_r     : word_t := (others => '0');
  signal a7_r, b7_r, c7_r     : word_t := (others => '0');   -- 2x + K
  signal mm_r                 : word_t := (others => '0');
  signal na_r, nb_r, nc_r     : word_t := (others => '0');   -- 2x - max - min + K
  signal v4_r, v5_r, v6_r, v7_r : std_logic := '0';
  signal v8_r                 : std_logic := '0';
  signal ca_r, cb_r, cc_r     : std_logic_vector(wo_c - 1 downto 0) := (others => '0');
begin

  -- cycles 1-4: exact products X = G A, Y = P B (Y's 2**Fg is wiring)
  u_x : entity work.mc_mult
    generic map (a_w => wv_c, b_w => wg_c + 1)
    port map (clk => clk, en => in_valid, a => signed(v_alpha), b => gop_c, p => xp);
  u_y : entity work.mc_mult
    generic map (a_w => wv_c, b_w => wp_c + 1)
    port map (clk => clk, en => in_valid, a => signed(v_beta), b => pop_c, p => yp);

  p_reg : process (clk)
    variable x_v, y_v, mx, mn : word_t;
  begin
    if rising_edge(clk) then
      vp_r <= in_valid & vp_r(1 to 3);
      -- cycle 5: the phase values (a + b + c = 0)
      if vp_r(4) = '1' then
        x_v := resize(xp, w_c);
        y_v := shift_left(resize(yp, w_c), fg_c);
        a_r <= shift_left(x_v, 1);
        b_r <= y_v - x_v;
        c_r <= -x_v - y_v;
        yn_r <= yp(yp'high);
      end if;
      v4_r <= vp_r(4);
      -- cycles 6-8 load only with their valid bit (clock enables: an idle stage holds,
      -- and a simulator does not re-evaluate its compares and sums every clock)
      -- cycle 6: the compares of max and min
      if v4_r = '1' then
        ab_r <= '1' when b_r > a_r else '0';
        ac_r <= '1' when c_r > a_r else '0';
        bc_r <= yn_r;
        a6_r <= a_r;
        b6_r <= b_r;
        c6_r <= c_r;
      end if;
      v5_r <= v4_r;
      -- cycle 7: max + min (the zero sequence, times -2); ties select equal values
      if v5_r = '1' then
        if ab_r = '1' then
          mx := c6_r when bc_r = '1' else b6_r;
          mn := c6_r when ac_r = '0' else a6_r;
        else
          mx := c6_r when ac_r = '1' else a6_r;
          mn := c6_r when bc_r = '0' else b6_r;
        end if;
        mm_r <= mx + mn;
        a7_r <= shift_left(a6_r, 1) + k_c;
        b7_r <= shift_left(b6_r, 1) + k_c;
        c7_r <= shift_left(c6_r, 1) + k_c;
      end if;
      v6_r <= v5_r;
      -- cycle 8: 2x - max - min + K
      if v6_r = '1' then
        na_r <= a7_r - mm_r;
        nb_r <= b7_r - mm_r;
        nc_r <= c7_r - mm_r;
      end if;
      v7_r <= v6_r;
      -- cycle 9: one rounding, clamp to [0, P]
      if v7_r = '1' then
        ca_r <= clamp_cmp(na_r);
        cb_r <= clamp_cmp(nb_r);
        cc_r <= clamp_cmp(nc_r);
      end if;
      v8_r <= v7_r;
      if rst = '1' then
        vp_r <= (others => '0');
        v4_r <= '0';
        v5_r <= '0';
        v6_r <= '0';
        v7_r <= '0';
        v8_r <= '0';
      end if;
    end if;
  end process p_reg;

  out_valid <= v8_r;
  cmp_a     <= ca_r;
  cmp_b     <= cb_r;
  cmp_c     <= cc_r;

end architecture rtl;
