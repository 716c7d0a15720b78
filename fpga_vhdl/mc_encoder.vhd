-- mc_encoder: encoder acquisition -- the absolute single-turn count to the
-- electrical angle, the multi-turn position and the speed estimate.
--
-- Bit-true twin of firmware_model/fpga/mc_encoder.py (class mc_encoder),
-- which documents the arithmetic; the benches prove the two equal
-- (cocotb_tests/test_mc_encoder.py).  One step per accepted count c:
--
--   theta_elec = frac(c * mc_pole_pairs_c)        exact product, FLOOR, WRAP
--   d1         = c - hist(0)                      WRAP to (1,-1,B): the shortest way round
--   position   = position + d1                    WRAP to mc_fmt_position_c (multi-turn)
--   dw         = c - hist(W-1)                    WRAP to (1,-1,B)
--   omega      = mc_enc_speed_gain_c * dw         HALF_UP, SAT to mc_fmt_omega_c
--   hist       = (c, hist(0), ..., hist(W-2))
--
-- with W = mc_velocity_per_current_c (a W-step difference: the mean of the
-- last W per-period differences).  The first step after rst fills the
-- history with c and sets position = c (turn 0): d1 = dw = 0.
--
-- State (cleared by rst), one bank per axis (generic axes_g; the axis code
-- is sampled with in_valid, an axis >= axes_g is ignored): hist_r (the W
-- counts of axis a, count k in bits (aW+k+1)B-1 downto (aW+k)B), primed_r
-- (bit a), position_r (axis a in bits (a+1)P-1 downto aP), all flat so a VPI
-- reader needs no array access.  With axes_g = 1 the axis port may be left
-- open (its default is axis 0).
--
-- Timing (the contract of firmware_model/fpga/_block.py): latency 6 cycles,
-- one count per clock (of any axes in any order).  Cycle 1: the history
-- update of the selected bank, the angle product, the one-step and the
-- W-step differences and the axis' position read into registers; cycle 2:
-- the position update (one adder: its operand is the bank's position read in
-- cycle 1, or the one being written in this cycle when the count before was
-- of the same axis) into the bank; cycles 2-5: the exact speed product
-- (mc_mult); cycle 6: its rounding and saturation, and the output
-- registers.  (In one cycle, the bank's multiplexer by the axis input, the
-- difference and the position's add were the three-axis top's critical
-- path: 109.9 MHz at grade 6, seed 1.)
-- Outputs hold while out_valid = '0'.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;
use work.mc_axes_pkg.all;

entity mc_encoder is
  generic (
    axes_g : positive := 1   -- axes sharing this instance: one state bank each
  );
  port (
    clk        : in  std_logic;
    rst        : in  std_logic;   -- synchronous, active high: history, primed, position cleared
    in_valid   : in  std_logic;
    axis       : in  std_logic_vector(mc_axis_width(axes_g) - 1 downto 0) := (others => '0');
    enc_count  : in  std_logic_vector(mc_fix_width(mc_fmt_theta_mech_c) - 1 downto 0);
    out_valid  : out std_logic;
    theta_elec : out std_logic_vector(mc_fix_width(mc_fmt_theta_elec_c) - 1 downto 0);
    omega      : out std_logic_vector(mc_fix_width(mc_fmt_omega_c) - 1 downto 0);
    position   : out std_logic_vector(mc_fix_width(mc_fmt_position_c) - 1 downto 0)
  );
end entity mc_encoder;

architecture rtl of mc_encoder is
  constant c_fmt_c   : mc_fix_fmt_t := mc_fmt_theta_mech_c;
  constant th_fmt_c  : mc_fix_fmt_t := mc_fmt_theta_elec_c;
  constant w_fmt_c   : mc_fix_fmt_t := mc_fmt_omega_c;
  constant pos_fmt_c : mc_fix_fmt_t := mc_fmt_position_c;
  constant d_fmt_c   : mc_fix_fmt_t := (s => 1, i => -1, f => c_fmt_c.f);  -- a count difference, +-1/2 turn
  constant window_c  : positive := mc_velocity_per_current_c;
  constant b_c       : positive := mc_fix_width(c_fmt_c);
  constant h_c       : positive := window_c * b_c;              -- history bits of one axis
  constant p_c       : positive := mc_fix_width(pos_fmt_c);

  subtype c_word_t   is std_logic_vector(b_c - 1 downto 0);
  subtype d_word_t   is std_logic_vector(mc_fix_width(d_fmt_c) - 1 downto 0);
  subtype th_word_t  is std_logic_vector(mc_fix_width(th_fmt_c) - 1 downto 0);
  subtype w_word_t   is std_logic_vector(mc_fix_width(w_fmt_c) - 1 downto 0);
  subtype pos_word_t is std_logic_vector(mc_fix_width(pos_fmt_c) - 1 downto 0);

  subtype h_word_t   is std_logic_vector(h_c - 1 downto 0);

  -- the state banks
  signal hist_r     : std_logic_vector(axes_g * h_c - 1 downto 0) := (others => '0');
  signal primed_r   : std_logic_vector(axes_g - 1 downto 0) := (others => '0');
  signal position_r : std_logic_vector(axes_g * p_c - 1 downto 0) := (others => '0');
  -- stage 1
  subtype ax_word_t  is std_logic_vector(mc_axis_width(axes_g) - 1 downto 0);
  signal th1_r      : th_word_t;
  signal dw_r       : d_word_t;
  signal d1_r       : d_word_t;     -- the one-step difference
  signal c1_r       : c_word_t;     -- the count (the position of a first step)
  signal posrd_r    : pos_word_t;   -- the axis' position as the bank held it
  signal first1_r   : std_logic;    -- the axis' first step after rst
  signal fwd1_r     : std_logic;    -- the count before was of the same axis: its position is pos2_r
  signal ax1_r      : ax_word_t := (others => '0');
  signal v1_r       : std_logic := '0';
  -- stage 2: the position update
  signal pos2_r     : pos_word_t;
  -- stages 2-5: the speed product (mc_mult), the angle and position delayed with it
  constant g_fmt_c  : mc_fix_fmt_t := mc_enc_speed_gain_fmt_c;
  constant gw_c     : natural := mc_fix_width(g_fmt_c) + 1 - g_fmt_c.s;   -- the gain as a signed operand
  constant dw_c     : natural := mc_fix_width(d_fmt_c);
  constant p_fmt_c  : mc_fix_fmt_t := mc_fix_mult_fmt(g_fmt_c, d_fmt_c);   -- the exact product
  function g_op return signed is
  begin
    if g_fmt_c.s = 1 then
      return signed(mc_enc_speed_gain_c);
    end if;
    return signed('0' & mc_enc_speed_gain_c);
  end function;
  constant g_op_c   : signed(gw_c - 1 downto 0) := g_op;
  signal p          : signed(gw_c + dw_c - 1 downto 0);
  type th_pipe_t  is array (2 to 5) of th_word_t;
  type pos_pipe_t is array (3 to 5) of pos_word_t;
  signal thp_r      : th_pipe_t;
  signal posp_r     : pos_pipe_t;
  signal vp_r       : std_logic_vector(2 to 5) := (others => '0');
  -- stage 5 (outputs)
  signal th_r       : th_word_t := (others => '0');
  signal w_r        : w_word_t := (others => '0');
  signal pos_r      : pos_word_t := (others => '0');
  signal v2_r       : std_logic := '0';
begin

  u_mult : entity work.mc_mult
    generic map (a_w => gw_c, b_w => dw_c)
    port map (clk => clk, en => v1_r, a => g_op_c, b => signed(dw_r), p => p);

  assert c_fmt_c.s = 0 and c_fmt_c.i = 0 and c_fmt_c.f = mc_encoder_bits_c
         and pos_fmt_c.s = 1 and pos_fmt_c.f = c_fmt_c.f
    report "mc_encoder: formats outside what the model accepts (see mc_encoder.py)" severity failure;

  p_reg : process (clk)
    variable h0_v, hl_v : c_word_t;
    variable h_v, hn_v  : h_word_t;
    variable pos_v      : pos_word_t;
    variable pa_v, pb_v : pos_word_t;
    variable pr_v       : std_logic;
  begin
    if rising_edge(clk) then
      -- stage 1: the history update of the axis' bank, the angle, the differences, the position read
      if in_valid = '1' then
        -- the bank of the axis (constant slices only: a mux per bank)
        h_v   := (others => '0');
        pos_v := (others => '0');
        pr_v  := '0';
        for a in 0 to axes_g - 1 loop
          if unsigned(axis) = a then
            h_v   := hist_r((a + 1) * h_c - 1 downto a * h_c);
            pos_v := position_r((a + 1) * p_c - 1 downto a * p_c);
            pr_v  := primed_r(a);
          end if;
        end loop;
        h0_v := h_v(b_c - 1 downto 0);   -- (d1 of a first step is not used: position = the count)
        if pr_v = '1' then
          hl_v := h_v(h_c - 1 downto h_c - b_c);
          hn_v := h_v(h_c - b_c - 1 downto 0) & enc_count;   -- (a null slice for W = 1)
        else
          hl_v := enc_count;
          for k in 0 to window_c - 1 loop
            hn_v((k + 1) * b_c - 1 downto k * b_c) := enc_count;
          end loop;
        end if;
        for a in 0 to axes_g - 1 loop
          if unsigned(axis) = a then
            hist_r((a + 1) * h_c - 1 downto a * h_c) <= hn_v;
            primed_r(a) <= '1';
          end if;
        end loop;
        d1_r     <= mc_fix_sub(enc_count, c_fmt_c, h0_v, c_fmt_c, d_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        dw_r     <= mc_fix_sub(enc_count, c_fmt_c, hl_v, c_fmt_c, d_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        c1_r     <= enc_count;
        posrd_r  <= pos_v;
        first1_r <= not pr_v;
        fwd1_r   <= v1_r when ax1_r = axis else '0';
        ax1_r    <= axis;
        th1_r    <= mc_fix_mult(enc_count, c_fmt_c, mc_pole_pairs_c, mc_pole_pairs_fmt_c, th_fmt_c,
                                mc_fix_rnd_floor, mc_fix_ovf_wrap);
      end if;
      v1_r <= in_valid when unsigned(axis) < axes_g else '0';
      -- stage 2: the position update, position + d1 (WRAP), or the count itself on a first step
      if v1_r = '1' then
        if first1_r = '1' then
          pa_v := (others => '0');
          pb_v := mc_fix_resize(c1_r, c_fmt_c, pos_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        else
          pa_v := posrd_r;
          if fwd1_r = '1' then
            pa_v := pos2_r;
          end if;
          pb_v := mc_fix_resize(d1_r, d_fmt_c, pos_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        end if;
        pos_v := mc_fix_add(pa_v, pos_fmt_c, pb_v, pos_fmt_c, pos_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        for a in 0 to axes_g - 1 loop
          if unsigned(ax1_r) = a then
            position_r((a + 1) * p_c - 1 downto a * p_c) <= pos_v;
          end if;
        end loop;
        pos2_r   <= pos_v;
        thp_r(2) <= th1_r;
      end if;
      -- stages 3-5: the product; the angle and position delayed with it
      -- (each stage loads with its valid bit: an idle one holds)
      if vp_r(2) = '1' then
        thp_r(3)  <= thp_r(2);
        posp_r(3) <= pos2_r;
      end if;
      for k in 3 to 4 loop
        if vp_r(k) = '1' then
          thp_r(k + 1)  <= thp_r(k);
          posp_r(k + 1) <= posp_r(k);
        end if;
      end loop;
      vp_r   <= v1_r & vp_r(2 to 4);
      -- stage 6: the speed (mc_fix_mult's rounding of the exact product), the output registers
      if vp_r(5) = '1' then
        w_r   <= mc_fix_resize(std_logic_vector(p(mc_fix_width(p_fmt_c) - 1 downto 0)), p_fmt_c, w_fmt_c,
                               mc_fix_rnd_half_up, mc_fix_ovf_sat);
        th_r  <= thp_r(5);
        pos_r <= posp_r(5);
      end if;
      v2_r <= vp_r(5);
      if rst = '1' then
        hist_r     <= (others => '0');
        primed_r   <= (others => '0');
        position_r <= (others => '0');
        v1_r       <= '0';
        vp_r       <= (others => '0');
        v2_r       <= '0';
      end if;
    end if;
  end process p_reg;

  out_valid  <= v2_r;
  theta_elec <= th_r;
  omega      <= w_r;
  position   <= pos_r;

end architecture rtl;
